"""results.h5 of a coupled run: the :class:`Recorder` that writes the windows as they complete
(fluid frames, probes, /structure/<name>/..., /coupling/windows), replays an earlier file on a
restart, and stops a run whose flow passes the Courant limit (:func:`courant_problem`).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from adapters.spec import Scene
from coupler.io.output import ResultsWriter, WriteError
from coupler.schemes.records import WindowRecord
from coupler.schemes.settings import CouplingError


def courant_problem(stats: dict, scene: Scene, t: float) -> str | None:
    """Why a window's flow is past the Courant limit, or None: the fluid's reported Courant number
    u_max dt_f / l0 (adapters/mps.py window stats) above its ``courant_limit`` (fluid_mps/timestep.py).
    A coupled run's dt is fixed at t = 0 (docs/method.md, "The time step"); a flow that speeds up past
    the limit stops the run as "diverged" rather than stepping on silently. An external fluid that
    reports no Courant number is not checked."""
    c, limit = stats.get("courant"), stats.get("courant_limit")
    if c is None or limit is None or not float(c) > float(limit):
        return None
    fl, k = scene.fluid, scene.coupling.k if scene.coupling is not None else 1
    return (f"the flow's Courant number u_max dt / l0 = {float(c):.3g} passed the limit {float(limit):g} at "
            f"t = {t:.6g} s (u_max {float(stats.get('u_max', 0.0)):.3g} m/s, fluid.dt {fl.dt:.3g} s, "
            f"fluid.spacing {fl.spacing:g} m): lower fluid.dt (structure.dt = coupling.k x fluid.dt, "
            f"coupling.k = {k}) so that u_max dt / l0 stays below {float(limit):g}")


class Recorder:
    """Writes a coupled run into results.h5 as the windows complete."""

    def __init__(self, scene: Scene, out: Path, mode: str, restarting: bool = False, run_id: str = ""):
        self.scene = scene = Scene.coerce(scene)
        self.probe_names = [p.name for p in scene.probes]
        self.restarting = restarting
        self.out = Path(out)
        self.mode, self.run_id = mode, run_id
        self.aside = None  # a damaged earlier results.h5, renamed to this when the restart commits
        self.descs = ({}, {})
        self._open()

    def _open(self):
        """A new results.h5 (under a temporary name on a restart: it replaces the earlier file only
        once the first window from the checkpoint has succeeded, :meth:`commit`)."""
        scene, output = self.scene, self.scene.output
        self.writer = ResultsWriter(self.out, scene.to_toml(), scene.dim, self.probe_names,
                                    write_xdmf=output.xdmf and output.frames,
                                    extra_attrs={"run": "coupled", "processes": self.mode, "run_id": self.run_id},
                                    defer_swap=self.restarting)
        self.writer.structure_xdmf = output.xdmf
        self.writer.structure_xdmf_interval = scene.scene.output_interval
        g = self.writer.f.create_group("coupling/windows")
        self.cols = {}
        for name in WindowRecord.fields(scene.dim):  # 3D: the force columns get their z component
            ints = ("window", "fluid_steps", "structure_steps", "iterations", "bytes", "converged")
            dtype = "i8" if name in ints else "f8"
            self.cols[name] = g.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))
        self.writer.reserve_chunks(len(self.cols) * 1024 * 8)
        self.buf = []
        self.theta = {}
        self.last_flush = time.perf_counter()
        self.frames_on = output.frames
        self.last_out = {}

    def on_start(self, f_desc, s_desc):
        self.descs = (f_desc, s_desc)
        w = self.writer
        w.set_attr("n_particles", int(f_desc.get("n_particles", 0)))
        w.set_attr("n_fluid", int(f_desc.get("n_fluid", 0)))
        w.set_attr("n_structure_particles", int(f_desc.get("n_structure_particles", 0)))
        kin = s_desc.get("kinematics", {})
        for i, st in enumerate(s_desc.get("structures", [])):
            attrs = {"kind": self.scene.structure.adapter, "length": st["length"], "thickness": st["thickness"],
                     "elements": st["n_elements"], "root": np.asarray(st["root"]),
                     "direction": np.asarray(st["direction"])}
            if attrs["kind"] == "beam":  # EI gives the bending moment in structure.xdmf
                from coupler.runs.structure import build_beam

                attrs["EI"] = build_beam(self.scene.structures[i], i).EI
            theta = kin.get(st["name"], {}).get("theta")  # a beam's nodal rotations; a 3D plate's are vectors
            w.add_structure(st["name"], len(st["nodes"]), attrs, rotation=theta is not None and np.ndim(theta) == 1)
        if self.restarting:  # the samples come from the earlier file (replay)
            return
        self._structure(s_desc.get("output", {}), kin)
        self._frames(f_desc.get("frames", []))
        w.flush()

    def replay(self, path, window: int, t: float, records=()):
        """Copy what an earlier run wrote up to the checkpoint (time t, windows < window).

        ``records``: the window records the checkpoint carries; those the earlier file never
        received (it flushes them every 2 s, a crash loses the rest) are taken from there."""
        import h5py

        from coupler.runs.fluid import replay_fluid

        eps = 1e-9 * max(1.0, abs(t))
        with h5py.File(path, "r") as f:
            replay_fluid(self.writer, f, t, self.probe_names)
            for name in f.get("structure", {}):
                g = f[f"structure/{name}"]
                for k in np.flatnonzero(g["time"][()] <= t + eps):
                    self.writer.structure(name, g["time"][k], g["nodes"][k], g["tip"][k], g["R"][k], g["theta"][k],
                                          rotation=g["rotation"][k] if "rotation" in g else None)
                self.theta[name] = float(g["theta"][()][g["time"][()] <= t + eps][-1])
            if "coupling/windows/window" in f:
                cols = {k: f[f"coupling/windows/{k}"][()] for k in WindowRecord.FIELDS}
                zs = {k: f[f"coupling/windows/{k}"][()] for k in WindowRecord.FIELDS_Z if f"coupling/windows/{k}" in f}
                for k in np.flatnonzero(cols["window"] < window):
                    r = WindowRecord(*[cols[c][k].item() for c in WindowRecord.FIELDS])
                    for c, v in zs.items():
                        setattr(r, c, v[k].item())
                    self.buf.append(r)
        have = {r.window for r in self.buf}
        self.buf.extend(r for r in records if r.window < window and r.window not in have)
        self.buf.sort(key=lambda r: r.window)
        self.flush()

    def replay_records(self, records, window: int):
        """Without an earlier results.h5: the window records the checkpoint carries."""
        self.buf.extend(r for r in records if r.window < window)
        self.flush()

    def replay_or_keep_aside(self, path, window: int, t: float, records, quiet: bool):
        """A restart's copy of the earlier results.h5; one that cannot be read back (damaged) does
        not stop the restart: said so, the new file starts from the checkpoint (its window records
        included) and the damaged one is kept as results.h5.damaged when the restart commits."""
        from coupler.runs.fluid import damaged_results

        if not path.exists():
            return self.replay_records(records, window)
        try:
            self.replay(path, window, t, records=records)
        except WriteError:
            raise
        except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
            self.writer.close("failed")  # our partial copy goes; the earlier file is not touched
            self.buf, self.theta = [], {}
            self._open()
            self.on_start(*self.descs)
            self.aside = damaged_results(path, exc, t, quiet, records=True)
            self.replay_records(records, window)

    def commit(self):
        """The restart's file becomes results.h5 (a damaged earlier one is renamed aside first)."""
        from coupler.runs.fluid import commit_results

        if not self.writer.committed:
            self.flush()
            commit_results(self.writer, self.aside)

    def _frames(self, frames):
        if not self.frames_on:
            return
        for fr in frames:
            self.writer.frame(fr["time"], fr["position"], fr["velocity"], fr["pressure"], fr["kind"])

    def _structure(self, outputs, kinematics=None):
        for name, o in outputs.items():
            raw = float(o["theta"])
            prev = self.theta.get(name)
            th = raw if prev is None else prev + ((raw - prev + 180.0) % 360.0 - 180.0)
            self.theta[name] = th
            self.writer.structure(name, o["time"], o["nodes"], o["tip"], o["R"], th,
                                  rotation=(kinematics or {}).get(name, {}).get("theta"))
        self.last_out = outputs

    def on_window(self, rec: WindowRecord, fo: dict, so: dict):
        self.removed = int(fo.get("stats", {}).get("removed", getattr(self, "removed", 0)))
        st = fo.get("stats", {})  # the fluid's PPE counts so far (an external fluid may not send them)
        self.ppe = {k: st[k] for k in ("ppe_missed", "ppe_failed", "ppe_worst") if k in st}
        self._frames(fo.get("frames", []))
        pr = fo.get("probes")
        if pr is not None and len(self.probe_names):
            for t, v in zip(np.asarray(pr["time"]), np.asarray(pr["values"])):
                self.writer.probe(float(t), v)
        self._structure(so.get("output", {}), so.get("kinematics", {}))
        self.buf.append(rec)
        if not self.writer.committed:  # the first window after a restart went well
            self.commit()
        if time.perf_counter() - self.last_flush > 2.0:
            self.flush()
        problem = courant_problem(st, self.scene, rec.t)  # the window is recorded, then the run stops
        if problem:
            raise CouplingError(problem, "diverged")

    def flush(self):
        if self.buf:
            self.writer._need(len(self.buf) * 8 * len(self.cols) + self.writer._pending_bytes())
            self.writer._guard("the window records", self._flush_rows)
        self.writer.flush()
        self.last_flush = time.perf_counter()

    def _flush_rows(self):
        n0 = self.cols["window"].shape[0]
        for name, ds in self.cols.items():
            ds.resize((n0 + len(self.buf),))
            ds[n0:] = [getattr(r, name) for r in self.buf]
        self.buf.clear()

    def close(self, status, **attrs):
        """Close results.h5 with ``status``; returns the reason when writing failed (else None)."""
        problem = None
        if self.writer.broken is None and self.writer.f.id.valid:
            try:
                self.flush()
            except WriteError as exc:
                problem = str(exc)
                self.buf.clear()
        return self.writer.close(status, **attrs) or problem
