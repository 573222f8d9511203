"""mpsfem, the application: the scene language (schema, parsing, checks), the ``mpsfem`` command
line, post-processing (plots, export, analysis), studies and the validation cases
(docs/architecture.md). ``import mpsfem`` gives the Python API of :mod:`mpsfem.api`:
:func:`load`, :func:`run`, :func:`read_results` (docs/python.md).

The coupling engine is the package ``coupler``, the solvers' participants ``adapters``, the
numerics ``fluid_mps`` and ``structure_fem``.
"""
import os
import sys

try:
    from coupler import __version__
except ImportError as _exc:  # another package answers to the name 'adapters' (coupler/__init__.py)
    if _exc.name == "adapters" and os.path.basename(sys.argv[0] if sys.argv else "") in ("mpsfem", "__main__.py", "-m"):
        sys.stderr.write(f"{_exc}\n")  # the command line: one line, exit 2, no traceback
        raise SystemExit(2) from None
    raise

__all__ = ["__version__", "load", "run", "read_results", "Results", "SceneError", "resolve"]


def __getattr__(name):  # the API is imported on first use: `mpsfem --version` stays fast
    if name in ("load", "run", "read_results", "Results", "resolve"):
        from mpsfem import api

        return getattr(api, name)
    if name == "SceneError":
        from adapters.base import SceneError

        return SceneError
    raise AttributeError(f"module 'mpsfem' has no attribute {name!r}")
