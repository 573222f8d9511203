"""Output: results.h5 and its XDMF indexes (output.py, xdmf.py), checkpoints (checkpoint.py) and
the progress line (progress.py).
"""
