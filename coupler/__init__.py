"""coupler: the coupling engine -- wire protocol and transport, coupling schemes, the peer runtime,
results and checkpoints, run drivers (docs/architecture.md). The application (scenes, the ``mpsfem``
command line, the Python API) is the package ``mpsfem``."""
__version__ = "0.1.0"


def _check_adapters_package() -> None:
    """``adapters`` is also the import name of an unrelated PyPI project (AdapterHub's): if that one is
    installed in the same environment, one of the two overwrites the other or the wrong one is imported.
    Stop at once with one line saying so, rather than fail later with an unrelated error."""
    import importlib.util

    spec = importlib.util.find_spec("adapters")
    where = getattr(spec, "origin", None) or (list(spec.submodule_search_locations or []) if spec else None)
    if spec is not None and spec.origin:
        try:
            with open(spec.origin, encoding="utf-8") as fh:
                if "MPSFEM_ADAPTERS = True" in fh.read():
                    return
        except OSError:
            pass
    raise ImportError(f"mpsfem: the package 'adapters' found at {where} is not mpsfem's (another project, "
                      "e.g. AdapterHub's 'adapters', uses the same import name): uninstall it "
                      "(pip uninstall adapters) or install mpsfem in a virtual environment of its own",
                      name="adapters")


_check_adapters_package()
