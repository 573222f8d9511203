"""A signal that lands right after a peer's message has left must not make its goodbye reuse the
sequence number: the hub refused it as out of sequence, and the run then waited for the heartbeat
timeout to stop (issue 23, item 7)."""
import os
import signal

import pytest

from coupler.runtime import signals


def test_a_goodbye_after_a_signal_right_after_a_send_is_accepted(closing):
    """The peer's reply leaves, SIGINT arrives before PeerLink counted its seq; the goodbye that
    follows must carry the next seq (before: the same one, refused as a replay)."""
    from coupler.wire.hub import Hub
    from coupler.wire.link import PeerLink

    hub = Hub("tcp://127.0.0.1:*", ["fluid"], peer_timeout=5.0)
    closing(hub)
    link = PeerLink(hub.endpoint, "fluid", hub_timeout=5.0)
    closing(link)
    link.hello({"role": "fluid"}, timeout=10.0)
    hub.wait_for_peers(timeout=10.0)
    seq = hub.send("fluid", "advance", {"dt": 0.1, "data": {}}, window=1)
    msg = link.recv(timeout=10.0)
    real_send = link._sock.send_multipart

    def send_then_signal(*args, **kwargs):
        out = real_send(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)  # lands at the next bytecodes, after the frames left
        return out

    with signals.handled(raise_now=True) as catcher:
        link._sock.send_multipart = send_then_signal
        with pytest.raises(signals.Interrupted):
            link.reply(msg, "result", {"data": {}})
            for _ in range(10000):
                pass
        link._sock.send_multipart = real_send
        catcher.raise_now = False
        link.send("error", {"code": "interrupted", "reason": "the fluid process was stopped (SIGINT)"})
    reply = hub.recv_reply("fluid", "result", window=1, seq=seq)
    assert reply.kind == "result"
    goodbye = hub.recv("fluid", timeout=10.0)  # before: refused as a replay, nothing arrived
    assert goodbye.kind == "error" and goodbye.body["code"] == "interrupted", goodbye
