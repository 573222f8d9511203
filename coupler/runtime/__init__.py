"""The peer side and the process life: the loop of mpsfem fluid|structure --connect (peer.py), the
external-program adapter (external.py) and signal handling (signals.py).
"""
