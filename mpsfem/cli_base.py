"""What the ``mpsfem`` commands share: the documented exit codes, the one-line usage error, and how
a run's status becomes its exit code, its last line and (``mpsfem coupler --status-file``) its status file."""
from __future__ import annotations

import json
from pathlib import Path
import sys

EXIT_SCENE = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130
EXIT_FAILED = 1
EXIT_PIPE = 141  # stdout's reader went away (128 + SIGPIPE)


def _where(out: Path) -> str:
    """Where the results are, said only when the file exists."""
    h5 = Path(out) / "results.h5"
    return f"results so far are in {h5}" if h5.is_file() else f"no results were written to {out}"


def _exit_code(status: str) -> int:
    return {"completed": 0, "diverged": EXIT_DIVERGED, "interrupted": EXIT_INTERRUPTED}.get(status, EXIT_FAILED)


def _outcome(res, quiet: bool, failed: str, completed: str) -> int:
    """The exit code of a run's status, and its one line on stderr: ``failed`` when it did not
    complete, else ``completed`` (unless --quiet)."""
    if res.status != "completed":
        print(failed, file=sys.stderr)
        return _exit_code(res.status)
    if not quiet:
        print(completed, file=sys.stderr)
    return 0


class UsageError(ValueError):
    """A bad flag or flag combination (e.g. CURVE settings): one line naming the flag, exit 2."""


def _write_status(args, status: str, message: str) -> None:
    """``mpsfem coupler --status-file F``: the coupler's final status and reason as JSON, which the
    launcher of ``mpsfem run`` shows on its last line when no results.h5 says it (best effort)."""
    path = getattr(args, "status_file", None)
    if not path:
        return
    try:
        Path(path).write_text(json.dumps({"status": status, "message": message}))
    except OSError:
        pass
