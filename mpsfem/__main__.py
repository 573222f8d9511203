"""``python -m mpsfem``: the mpsfem command line (mpsfem/cli.py)."""
from mpsfem.cli import main

raise SystemExit(main())
