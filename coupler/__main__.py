"""``python -m coupler``: the mpsfem command line (coupler/app/cli.py)."""
from coupler.app.cli import main

raise SystemExit(main())
