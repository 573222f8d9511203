"""numba's kernel cache: what is compiled, compiling it off the clock, and ``mpsfem cache``.

The fluid's kernels (fluid_mps) and the beam's (structure_fem) are compiled by numba the first
time they run and kept in numba's on-disk cache (``__pycache__`` beside the installed sources, or
``NUMBA_CACHE_DIR``); later processes load them in about a second. The first compile takes 30 s
on an idle 2-core machine and minutes on a busy one, which is why a peer process never compiles
in the thread that answers the coupler: it says hello first and then compiles in a child process
(:func:`compile_in_child`) while its transport thread keeps heartbeating
(coupler/runtime/peer.py). ``mpsfem cache`` shows the cache, ``mpsfem cache build`` fills it
before any run (as after ``pip install`` on a cluster's login node), ``mpsfem cache clear``
empties it.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path
import pkgutil
import subprocess
import sys
import time

#: the package of each role's kernels
PACKAGES = {"fluid": "fluid_mps", "structure": "structure_fem"}


def cache_entries(package: str):
    """``[(kernel, index file, present)]`` of every ``cache=True`` numba kernel of ``package``."""
    try:
        pkg = importlib.import_module(package)
    except ImportError:
        return []
    rows = []
    for info in pkgutil.iter_modules(pkg.__path__):
        try:
            mod = importlib.import_module(f"{package}.{info.name}")
        except Exception:  # noqa: BLE001 - a module that does not import holds no kernel of ours
            continue
        for name, obj in sorted(vars(mod).items()):
            cache = getattr(obj, "_cache", None)
            locator = getattr(getattr(cache, "_impl", None), "locator", None)
            if locator is None or getattr(obj, "__module__", None) != mod.__name__:
                continue
            try:
                index = Path(locator.get_cache_path()) / cache._cache_file._index_name
            except AttributeError:  # numba internals of another version: not counted
                continue
            rows.append((f"{mod.__name__}.{name}", index, index.exists()))
    return rows


def compiled(package: str = "fluid_mps") -> bool:
    """Whether ``package``'s kernels are in the cache (False on a first run, or after the sources
    changed); a partial cache (kernels that no step calls) still counts as compiled."""
    rows = cache_entries(package)
    found = sum(1 for _, _, present in rows if present)
    missing = len(rows) - found
    return not (missing and found < missing)


def warm_up(role: str) -> None:
    """Compile (or load from the cache) every kernel a step of ``role`` runs, on a tiny case."""
    if role == "fluid":
        from adapters.mps import warm_up as fluid_warm_up

        fluid_warm_up()
    else:
        from adapters.beam import warm_up as beam_warm_up

        beam_warm_up()


def compile_in_child(role: str, alive=lambda: True, poll: float = 0.2) -> int:
    """:func:`warm_up` of ``role`` in a child Python process, waited for without holding the GIL
    (so this process's other threads -- the wire's heartbeats -- run meanwhile). ``alive()`` is
    asked every ``poll`` seconds; when it says False the child is stopped. Returns the child's exit
    status (0: the cache is filled; this process then loads the kernels in about a second)."""
    code = f"from coupler.runtime.kernels import warm_up; warm_up({role!r})"
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL)
    try:
        while child.poll() is None:
            if not alive():
                child.terminate()
                break
            time.sleep(poll)
    finally:  # an interrupt (Ctrl-C) or a lost coupler takes the child along
        if child.poll() is None:
            child.terminate()
        try:
            child.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    return child.returncode


def summary() -> list[str]:
    """The lines of ``mpsfem cache``: per package, where the cache is and how many kernels it holds."""
    lines = []
    env = os.environ.get("NUMBA_CACHE_DIR")
    lines.append(f"numba cache: {env} (NUMBA_CACHE_DIR)" if env else
                 "numba cache: beside the installed sources (__pycache__; set NUMBA_CACHE_DIR to move it)")
    for role, package in PACKAGES.items():
        rows = cache_entries(package)
        have = sum(1 for _, _, present in rows if present)
        folders = sorted({str(index.parent) for _, index, _ in rows})
        state = "compiled" if compiled(package) else "not compiled (the first run compiles it)"
        lines.append(f"{role:9s} {package}: {have} of {len(rows)} kernels cached, {state}; "
                     f"{', '.join(folders) or '-'}")
    return lines


def build(roles=("fluid", "structure")) -> list[tuple[str, float]]:
    """Compile the kernels of ``roles`` into the cache, each in a child process; [(role, seconds)].
    Raises RuntimeError naming the role whose compile failed."""
    took = []
    for role in roles:
        t0 = time.perf_counter()
        rc = compile_in_child(role)
        if rc != 0:
            raise RuntimeError(f"compiling the {role} kernels failed (exit status {rc})")
        took.append((role, time.perf_counter() - t0))
    return took


def clear() -> int:
    """Delete the cached files of every kernel of ours (index and data); the number removed."""
    removed = 0
    for package in PACKAGES.values():
        for _, index, _ in cache_entries(package):
            stem = index.name[: -len(".nbi")] if index.name.endswith(".nbi") else index.stem
            for f in index.parent.glob(f"{stem}*"):
                if f.suffix in (".nbi", ".nbc"):
                    try:
                        f.unlink()
                        removed += 1
                    except OSError:
                        pass
    return removed
