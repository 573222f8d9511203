"""The wire: message format and checks (protocol.py), errors (errors.py), CURVE keys (keys.py), the
ZeroMQ endpoint (endpoint.py), the coupler's hub (hub.py) and the peers' link (link.py);
docs/protocol.md.
"""
