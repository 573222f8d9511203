"""Signals that are never lost, and every end that says what happened (issue 23, items 6 and 7).

* a first signal whose exception Python dropped (raised inside a ``__del__`` or a weakref callback)
  must not disable the later ones, and a coupled run still stops at the next window;
* (tests/wire/test_signal_sends.py: a signal right after a send keeps the sequence numbers);
"""
import gc
import os
import signal

import pytest

from coupler.runtime import signals


class _SignalsSelfOnDelete:
    """An object whose ``__del__`` sends SIGINT to this process: the handler's exception is raised
    inside ``__del__``, where Python prints "Exception ignored" and drops it."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # the handler runs at one of these bytecodes
            pass


def _drop_a_signal():
    _SignalsSelfOnDelete()
    gc.collect()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the dropped exception
def test_a_dropped_first_signal_leaves_the_later_ones_working():
    with signals.handled(raise_now=True) as catcher:
        _drop_a_signal()
        assert catcher.received == "SIGINT"  # it came, and its exception was dropped
        with pytest.raises(signals.Interrupted):
            catcher.check()  # a loop's check between windows sees it
        with pytest.raises(signals.Interrupted):  # and a second Ctrl-C raises again
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10000):
                pass


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_coupled_run_stops_at_the_next_window_after_a_dropped_signal(tmp_path, monkeypatch):
    """The signal arrives during window 3 and its exception is dropped: the run ends "interrupted"
    (before, it went on to t_end and said "completed")."""
    from mpsfem.scene import load
    from coupler.runs import coupled

    sc = load("dam_break_plate", ["scene.t_end=0.2", "fluid.spacing=0.02", "coupling.checkpoint_interval=0"])
    on_window = coupled.Recorder.on_window

    def dropping(self, rec, fo, so):
        if rec.window == 3:
            _drop_a_signal()
        return on_window(self, rec, fo, so)

    monkeypatch.setattr(coupled.Recorder, "on_window", dropping)
    res = coupled.run_coupled(sc, tmp_path / "run", quiet=True)
    assert res.status == "interrupted", (res.status, res.message)
    assert "SIGINT" in res.message
    assert res.time < 0.1
