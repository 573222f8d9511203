"""The ``mpsfem`` commands around a run: ``scenes``, ``validate``, ``verify``, ``cache``, ``plot``,
``export`` and ``study``."""
from __future__ import annotations

import json
import sys

from mpsfem.cli_base import EXIT_FAILED, EXIT_SCENE
from mpsfem.scene import builtin_scenes, load, parse_toml, read_scene_text


def _cache(args) -> int:
    """mpsfem cache [show|build|clear]: what numba has compiled, compile it now, or delete it."""
    from coupler.runtime import kernels

    if args.action == "build":
        try:
            took = kernels.build()
        except RuntimeError as exc:
            print(f"mpsfem cache: {exc}", file=sys.stderr)
            return EXIT_FAILED
        print("built: " + ", ".join(f"{role} kernels in {s:.1f} s" for role, s in took))
    elif args.action == "clear":
        print(f"removed {kernels.clear()} cached kernel files")
    for line in kernels.summary():
        print(line)
    return 0


def _scenes() -> int:
    for name, path in builtin_scenes().items():
        text, src = read_scene_text(str(path))
        raw = parse_toml(text, src)
        desc = raw.get("scene", {}).get("description", "")
        print(f"{name:18s} {desc}")
    return 0


def _validate(args) -> int:
    sc = load(args.scene, args.overrides)
    info = sc.scene
    if sc.fluid is None:
        from coupler.runs.structure import structure_summary

        summary = structure_summary(sc)
        mode = "static" if sc.structure.static else f"dynamic, dt {sc.structure.dt} s"
        print(f"{info.name}: valid; structure only ({mode}), t_end {info.t_end} s")
        print(summary)
        return 0
    from coupler.runs.fluid import build_particles

    fl = sc.fluid
    pos, _, kind, _ = build_particles(sc)
    n_fluid = int((kind == 0).sum())
    print(f"{info.name}: valid; {len(pos)} particles ({n_fluid} fluid), "
          f"t_end {info.t_end} s, spacing {fl.spacing} m")
    from mpsfem.scene_checks import MEMORY_FRACTION, available_memory, memory_estimate

    from fluid_mps.geometry import lattice_interior

    thi = sc.tank.interior[1]
    _, snapped = lattice_interior(sc.tank.interior, fl.spacing, sc.tank.open_top)
    moved = [f"{'xyz'[d]} {thi[d]:g} -> {snapped[d]:.12g} m" for d in range(info.dim) if snapped[d] != thi[d]]
    if moved:
        print(f"  tank: sides not whole multiples of the spacing stand on the nearest lattice plane "
              f"({', '.join(moved)}; tank.interior's lower corner fixes the lattice)")
    need, have = memory_estimate(info.dim, len(pos), n_fluid), available_memory()
    print(f"  memory: about {need / 1e6:.0f} MB estimated for {info.dim}D ({have / 1e9:.3g} GB available; "
          f"scenes above {MEMORY_FRACTION:.0%} of it are refused)")
    if sc.structures and info.dim == 3:
        from adapters.plate import build_plate

        for i, st in enumerate(sc.structures):
            plate = build_plate(st, i)
            print(f"  structure {st.name}: plate {st.length:g} m x {st.width:g} m, h {st.thickness:g} m, "
                  f"{st.elements} x {st.elements_width} MITC4 elements, clamped {', '.join(st.clamped) or '-'}, "
                  f"f1 {plate.natural_frequencies(1)[0][0]:.4g} Hz, {len(st.loads)} load(s)")
    elif sc.structures:
        from coupler.runs.structure import structure_summary

        print(structure_summary(sc))
    if sc.coupling is not None:
        cp, ss, l0 = sc.coupling, sc.structure, fl.spacing
        parts = ", ".join(f"{st.name} {int(round(st.length / l0)) * int(round(st.thickness / l0))} "
                          f"({int(round(st.thickness / l0))} layers)" if getattr(st, "kind", "beam") == "beam" else
                          f"{st.name} about {round(st.length / l0) * round(st.width / l0) * round(st.thickness / l0)}"
                          f" ({int(round(st.thickness / l0))} layers)" for st in sc.structures)
        print(f"  coupled: {cp.scheme}, k {cp.k}, fluid dt {fl.dt:g} s, structure dt "
              f"{ss.dt:g} s, fluid {fl.adapter}, structure {ss.adapter}; "
              f"structure particles: {parts}")
    return 0


def _verify(args) -> int:
    from mpsfem import verify

    if args.list:
        for name, (_, doc) in verify.CASES.items():
            print(f"{name:22s} {doc}")
        return 0
    unknown = [c for c in args.cases if c not in verify.CASES]
    if unknown:
        print(f"mpsfem: unknown verification case(s) {', '.join(unknown)} (known: {', '.join(verify.CASES)})",
              file=sys.stderr)
        return EXIT_SCENE
    rows = verify.run_cases(args.cases or list(verify.CASES))
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(verify.table(rows))
    return 0 if all(r["pass"] for r in rows) else 1


def _plot(args) -> int:
    from mpsfem.plots import have_matplotlib, parse_times, plot_run
    from mpsfem.results import ResultsError

    if not have_matplotlib():
        print("mpsfem plot: matplotlib is not installed (pip install 'mpsfem[plot]' or pip install matplotlib)",
              file=sys.stderr)
        return EXIT_SCENE
    try:
        files, notes = plot_run(args.dir, times=parse_times(args.times), animation=not args.no_animation,
                                fmt=args.format, dpi=args.dpi, magnify=args.magnify)
    except ResultsError as exc:  # PlotError too
        print(f"mpsfem plot: {exc}", file=sys.stderr)
        return EXIT_SCENE
    return _report_files("plot", files, notes)


def _export(args) -> int:
    from mpsfem.export import ExportError, export_run

    vtk, csv_ = (args.vtk, args.csv) if (args.vtk or args.csv) else (True, True)
    try:
        files, notes = export_run(args.dir, vtk=vtk, csv_=csv_, out=args.out)
    except ExportError as exc:
        print(f"mpsfem export: {exc}", file=sys.stderr)
        return EXIT_SCENE
    return _report_files("export", files, notes)


def _report_files(command: str, files, notes) -> int:
    """The notes of ``mpsfem plot|export`` on stderr, the files written one per line on stdout."""
    for n in notes:
        print(f"mpsfem {command}: {n}", file=sys.stderr)
    for p in files:
        print(p)
    return 0


def _study(args) -> int:
    import shlex

    from mpsfem.study import StudyError, parse_vary, run_study

    try:
        varies = [parse_vary(v) for v in args.vary]
        command = "mpsfem study " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["study"] else ""
        res = run_study(args.scene, varies, args.overrides, args.reference, args.jobs, args.out,
                        timeout=args.timeout, metric=args.metric, command=command, reuse=args.reuse)
    except StudyError as exc:
        print(f"mpsfem study: {exc}", file=sys.stderr)
        return EXIT_SCENE
    print(res["markdown"], end="")
    for n in res["notes"]:
        print(f"mpsfem study: {n}", file=sys.stderr)
    print("mpsfem study: wrote " + ", ".join(str(p) for p in res["files"]), file=sys.stderr)
    return 0
