"""The participant contract (adapters/base.py): one protocol, a phase guard, one set of error codes."""
import ast
from pathlib import Path
import re

import numpy as np
import pytest

from adapters import create
from adapters.base import (CALLS, OUTPUT_KEYS, Adapter, AdapterError, ErrorCode, Participant, PhaseGuard,
                           merge_result, split_result)
from coupler.runtime.external import ExternalAdapter
from coupler.schemes.handles import LocalHandle, RemoteHandle
from mpsfem.scene import resolve  # the schema fills in every default

ROOT = Path(__file__).resolve().parents[2]
BEAM = {"name": "plate", "root": [0.0, 0.0], "direction": [0.0, 1.0], "length": 1.0, "thickness": 0.05,
        "elements": 4, "density": 1000.0, "youngs_modulus": 1e7, "rayleigh": [0.0, 0.0], "geometry": "linear"}
STRUCTURE_CONFIG = {"scene": resolve({"scene": {"name": "toy", "t_end": 1.0},
                                     "structure": {"dt": 0.01}, "structures": [BEAM]}), "dt": 0.01}


def _public(cls):
    return {n for n in dir(cls) if not n.startswith("_") and callable(getattr(cls, n))}


@pytest.mark.parametrize("cls", ["adapters.mps:MPSAdapter", "adapters.beam:BeamAdapter",
                                 "adapters.skfem:SkfemAdapter", "adapters.toy:AddedMassFluid",
                                 "coupler.runtime.external:ExternalAdapter"])
def test_every_adapter_and_both_handles_satisfy_one_protocol(cls):
    from adapters.registry import load

    adapter = load(cls)
    assert set(CALLS) <= _public(adapter) and issubclass(adapter, Adapter)
    for handle in (LocalHandle, RemoteHandle):
        assert set(CALLS) <= _public(handle)
        assert not {"save", "restore", "export", "import_", "take_bytes"} & _public(handle)
    assert isinstance(LocalHandle("structure", create("structure", "beam")), Participant)
    assert isinstance(create("fluid", "added_mass"), Participant)
    assert isinstance(ExternalAdapter("structure"), Participant)


def test_advance_returns_interface_data_and_output_comes_through_its_own_call():
    s = create("structure", "beam")
    desc = s.initialize(STRUCTURE_CONFIG)
    F = np.zeros((5, 3))
    F[:, 0] = 10.0
    data = s.advance(0, 0.0, 0.01, {"loads": {"plate": F}})
    assert set(data) == {"kinematics"}
    out = s.output()
    assert set(out) == {"output", "stats"} and out["stats"]["steps"] == 1
    assert out["output"]["plate"]["time"] == pytest.approx(0.01)
    f = create("fluid", "added_mass")
    f.initialize({"options": {"added_mass": 50.0, "pressure": 100.0}, "structures": desc["structures"],
                  "kinematics": desc["kinematics"]})
    loads = f.advance(0, 0.0, 0.01, {"kinematics": data["kinematics"]})
    assert set(loads) == {"loads"} and loads["loads"]["plate"].shape == (5, 3)
    assert set(f.output()) == {"frames", "stats"}
    # the wire carries both in one result body; the remote handle splits it again
    body = merge_result(data, out)
    assert split_result(body) == (data, out) and set(OUTPUT_KEYS) >= set(out)


def test_phase_guard_names_the_call_made_out_of_order():
    s = create("structure", "beam")
    assert s.phase == "created"
    with pytest.raises(AdapterError, match=r"advance called before initialize \(phase: created\)") as ei:
        s.advance(0, 0.0, 0.01, {})
    assert ei.value.code == ErrorCode.OUT_OF_ORDER == "out_of_order"
    for call, args in (("save_state", ()), ("export_state", ()), ("output", ())):
        with pytest.raises(AdapterError, match=f"{call} called before initialize"):
            getattr(s, call)(*args)
    s.initialize(STRUCTURE_CONFIG)
    assert s.phase == "initialized"
    with pytest.raises(AdapterError, match=r"output called before advance \(phase: initialized\)"):
        s.output()
    with pytest.raises(AdapterError, match=r"initialize called twice \(phase: initialized\)"):
        s.initialize(STRUCTURE_CONFIG)
    s.save_state()
    s.advance(0, 0.0, 0.01, {"loads": {}})
    assert s.phase == "advanced" and s.output()["stats"]["steps"] == 1
    s.restore_state()  # the output of that advance no longer describes the state
    with pytest.raises(AdapterError, match="output called before advance"):
        s.output()
    s.import_state(s.export_state())
    assert s.phase == "initialized"
    assert s.finalize() == {} and s.phase == "finalized"
    with pytest.raises(AdapterError, match=r"advance called after finalize \(phase: finalized\)"):
        s.advance(1, 0.01, 0.01, {})
    with pytest.raises(AdapterError, match="finalize called after finalize"):
        s.finalize()


def test_a_failed_advance_leaves_no_output_and_the_window_can_be_retried():
    s = create("structure", "beam")
    s.initialize(STRUCTURE_CONFIG)
    s.save_state()
    bad = np.full((5, 3), np.nan)
    with pytest.raises(AdapterError) as ei:
        s.advance(0, 0.0, 0.01, {"loads": {"plate": bad}})
    assert ei.value.code == ErrorCode.BAD_LOAD and s.phase == "initialized"
    with pytest.raises(AdapterError, match="output called before advance"):
        s.output()
    s.restore_state()
    s.advance(0, 0.0, 0.01, {"loads": {}})
    assert s.output()["stats"]["steps"] == 1


def test_local_handle_guards_a_participant_without_the_base_class():
    class Bare:  # satisfies the protocol, no guard of its own
        name = "bare"

        def initialize(self, config):
            return {}

        def advance(self, window, t, dt, data_in):
            return {"loads": {}}

        def output(self):
            return {"stats": {"steps": 1}}

        def save_state(self, tag="window"): ...

        def restore_state(self, tag="window"): ...

        def export_state(self):
            return b""

        def import_state(self, data): ...

        def finalize(self):
            return {}

    h = LocalHandle("fluid", Bare())
    with pytest.raises(AdapterError, match=r"fluid: advance called before initialize \(phase: created\)"):
        h.advance(0, 0.0, 0.1, {})
    h.initialize({})
    with pytest.raises(AdapterError, match="finish called before start"):
        h.finish()
    assert h.advance(0, 0.0, 0.1, {}) == {"loads": {}}
    out = h.output()
    assert out["stats"]["steps"] == 1 and out["stats"]["wall"] >= 0.0  # wall measured by the handle


def test_remote_handle_splits_the_result_into_interface_data_and_output():
    """On the wire one result carries both; the handle returns them through advance and output()."""
    class Reply:
        def __init__(self, body):
            self.body = body

    class FakeHub:  # the two calls of the hub a RemoteHandle makes
        seq = 0

        def send(self, name, kind, body, window=0, time=0.0):
            self.seq += 1
            self.last = kind
            return self.seq

        def recv_reply(self, name, kind, window, seq, timeout):
            if kind == "result":
                return Reply({"data": {"kinematics": {"plate": {"x": np.ones((2, 2))}}, "output": {"plate": {}},
                                       "stats": {"steps": 5}}})
            return Reply({"tag": "window"})

    r = RemoteHandle("structure", FakeHub())
    with pytest.raises(AdapterError, match="output called before advance"):
        r.output()
    assert set(r.advance(0, 0.0, 0.01, {"loads": {}})) == {"kinematics"}
    assert r.output() == {"output": {"plate": {}}, "stats": {"steps": 5}}
    r.restore_state()
    assert r.hub.last == "restore"
    with pytest.raises(AdapterError, match="output called before advance"):
        r.output()


def test_phase_guard_table_covers_every_call():
    g = PhaseGuard("x")
    assert set(g.ALLOWED) == set(CALLS)
    for call in CALLS:
        assert getattr(Adapter, call).__guarded__


# ----------------------------------------------------------------------------------- error codes
CODE_CALLS = {"AdapterError": 1, "ProtocolError": 1, "error_body": 0, "RemoteError": 1, "ReplyMismatch": 2}


def _codes_in_source():
    """(file, line, code) of every code given as a literal or an ErrorCode member to the calls that
    put a code on the wire or in an AdapterError, in adapters/ and coupler/."""
    found = []
    for path in sorted((ROOT / "adapters").rglob("*.py")) + sorted((ROOT / "coupler").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.Call):
                continue
            name = getattr(node.func, "id", None) or getattr(node.func, "attr", None)
            if name not in CODE_CALLS:
                continue
            pos = CODE_CALLS[name]
            given = [k.value for k in node.keywords if k.arg == "code"]
            if len(node.args) > pos:
                arg = node.args[pos]
            elif given:
                arg = given[0]
            else:
                continue
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                found.append((path.name, node.lineno, arg.value))
            elif isinstance(arg, ast.Attribute) and getattr(arg.value, "id", None) == "ErrorCode":
                found.append((path.name, node.lineno, ErrorCode[arg.attr].value))
    return found


def test_every_code_sent_or_raised_is_a_member_of_the_one_enum():
    found = _codes_in_source()
    assert len(found) > 40  # the scan sees the protocol's, the transport's and the adapters' codes
    values = {c.value for c in ErrorCode}
    stray = [f for f in found if f[2] not in values]
    assert not stray, f"codes that are not ErrorCode members: {stray}"
    used = {f[2] for f in found}
    assert {"bad_field", "diverged", "bad_load", "bad_config", "unknown_peer", "out_of_order"} <= used


def test_protocol_doc_lists_every_error_code():
    text = (ROOT / "docs" / "protocol.md").read_text()
    section = text[text.index("| code | meaning |"):text.index("## 8.")]
    listed = set(re.findall(r"^\| `([a-z_]+)`(?:, `([a-z_]+)`)? \|", section, re.M))
    listed = {c for pair in listed for c in pair if c}
    assert listed == {c.value for c in ErrorCode}


def test_error_body_sends_the_code_as_a_plain_string():
    from coupler.wire.protocol import Message, decode, encode, error_body

    body = error_body(ErrorCode.DIVERGED, "fluid diverged")
    assert type(body["code"]) is str and body["code"] == "diverged"
    back = decode(encode(Message("fluid", "error", body=body)))
    assert back.body["code"] == ErrorCode.DIVERGED
    assert AdapterError("x", "a_word_of_another_program").code == "a_word_of_another_program"
    assert AdapterError("x", "diverged").code is ErrorCode.DIVERGED


def test_a_window_load_of_the_wrong_size_or_not_finite_is_refused_by_name():
    """The beam checks the size of the interface load it receives, as the plate does (one helper,
    structure_setup.window_load): bad_load naming the structure and the counts."""
    import numpy as np

    s = create("structure", "beam")
    s.initialize(STRUCTURE_CONFIG)
    name = STRUCTURE_CONFIG["scene"]["structures"][0]["name"]
    with pytest.raises(AdapterError, match=rf"structure '{name}': window 0 sent 4 interface load values, the "
                                           rf"structure has \d+ \(n_nodes x 3: F_x, F_y, M\)") as ei:
        s.advance(0, 0.0, 0.01, {"loads": {name: np.zeros(4)}})
    assert ei.value.code == ErrorCode.BAD_LOAD
    s2 = create("structure", "beam")
    s2.initialize(STRUCTURE_CONFIG)
    n = s2.solvers[name].beam.ndof
    bad = np.zeros(n)
    bad[3] = np.nan
    with pytest.raises(AdapterError, match="non-finite interface load in window 0") as ei:
        s2.advance(0, 0.0, 0.01, {"loads": {name: bad}})
    assert ei.value.code == ErrorCode.BAD_LOAD
