"""The coupling of a scene's fluid and structure, window after window (docs/coupling.md).

One coupling window is one structure step ``dt_s = k dt_f`` (k integer). :class:`Coupling` is the
facade a run drives (``initialize``, ``run`` / ``step_window``, ``finalize``, the checkpoint state);
what happens within a window is the business of its scheme, one class each, chosen by name from
:data:`SCHEME_CLASSES` (coupler/schemes/scheme.py has the interface):

* ``serial-explicit`` and ``parallel-explicit``: :class:`~coupler.schemes.explicit.SerialExplicit`,
  :class:`~coupler.schemes.explicit.ParallelExplicit` (coupler/schemes/explicit.py), with the
  added-mass instability and oscillation checks;
* ``implicit``: :class:`~coupler.schemes.implicit.Implicit` (coupler/schemes/implicit.py), fixed-point
  iterations with an accelerator (coupler/schemes/accelerators.py, chosen from :data:`ACCELERATOR_CLASSES`)
  and the safeguards trust region, Newton fallback and window splits (coupler/schemes/safeguards.py).

The interface data are read through the :class:`~coupler.schemes.layout.InterfaceLayout` of the
structures (coupler/schemes/layout.py), built at ``initialize`` from the structure's description,
which alone knows a 2D beam from a 3D plate.

The schedule talks to two *handles* with the calls of :class:`adapters.base.Participant`
whether the participants live in this process (``LocalHandle``) or in other processes behind
the ZeroMQ hub (``RemoteHandle``, coupler/schemes/handles.py): ``advance`` hands over the
interface data, ``output()`` what the window produced for the results (stats, frames, probes).
Every window leaves a record (window, t, fluid steps, structure steps, iterations, residual,
wall time of each side, bytes exchanged) for ``/coupling/windows`` in results.h5.
"""
from __future__ import annotations

import logging
import math
import time

from adapters.base import merge_result

from .accelerators import IQNILS, Aitken, Constant
from .explicit import ParallelExplicit, SerialExplicit
from .implicit import Implicit
from .layout import InterfaceLayout
from .layout import pack as _pack  # noqa: F401  (the names of the vector packing before the layout)
from .layout import predict  # noqa: F401
from .layout import unpack as _unpack  # noqa: F401
from .records import WindowRecord
from .safeguards import OscillationCheck
from .safeguards import joined as _joined  # noqa: F401
from .settings import NONCONVERGENCE, SCHEMES, Settings

log = logging.getLogger("mpsfem")

# coupling.scheme -> the class that takes its windows (every name of settings.SCHEMES)
SCHEME_CLASSES = {cls.name: cls for cls in (SerialExplicit, ParallelExplicit, Implicit)}

# coupling.accelerator -> the accelerator of the implicit iterate, of the settings and the layout
ACCELERATOR_CLASSES = {
    "iqn-ils": lambda s, layout: IQNILS(s.relaxation, s.iqn_columns, s.iqn_reuse, s.iqn_filter),
    "aitken": lambda s, layout: Aitken(s.relaxation, layout.field_groups()),
    "constant": lambda s, layout: Constant(s.relaxation),
}


class Coupling:
    """Runs the windows of a coupled scene between a fluid and a structure handle.

    ``on_window(record, fluid_out, structure_out)`` is called after every accepted window (the
    recorder writes frames, probes, structure output and the record), each ``*_out`` the side's
    interface data and its ``output()`` in one map (:meth:`_result`);
    ``traffic()`` returns the bytes exchanged since the last call (0 in one process).
    """

    def __init__(self, settings: Settings, fluid, structure, on_window=None, traffic=None, on_start=None):
        if settings.scheme not in SCHEMES or settings.scheme not in SCHEME_CLASSES:
            raise ValueError(f"unknown coupling scheme {settings.scheme!r}")
        if settings.on_nonconvergence not in NONCONVERGENCE:
            raise ValueError(f"on_nonconvergence must be one of {NONCONVERGENCE}, not {settings.on_nonconvergence!r}")
        self.s = settings
        self.scheme = SCHEME_CLASSES[settings.scheme](self)
        self.fluid = fluid
        self.structure = structure
        self.on_window = on_window or (lambda *a: None)
        self.on_start = on_start or (lambda *a: None)
        self.traffic = traffic or (lambda: 0)
        self.records: list[WindowRecord] = []
        self.residuals: list[float] = []
        self.window = 0
        self.time = 0.0
        self.checkpointer = None
        self.layout: InterfaceLayout | None = None
        self.nonconverged = 0  # implicit windows that reached max_iterations
        self.trust_cuts = 0  # implicit steps shortened by the trust region
        self.newton_windows = 0  # implicit windows that went on by Newton's method
        self.split_windows = 0  # implicit windows taken as two halves (window_splits)
        self.oscillation = None  # the explicit-coupling limit cycle, once detected (dict)

    # --------------------------------------------------------------- setup
    def initialize(self, fluid_config: dict, structure_config: dict):
        s_desc = self.structure.initialize(structure_config)
        fluid_config = dict(fluid_config)
        fluid_config["structures"] = s_desc.get("structures", [])
        fluid_config["kinematics"] = s_desc.get("kinematics", {})
        f_desc = self.fluid.initialize(fluid_config)
        self.s_desc, self.f_desc = s_desc, f_desc
        self.kin = s_desc.get("kinematics", {})
        self.layout = InterfaceLayout.from_description(s_desc.get("structures", []), self.kin)
        self.last_loads = self.layout.zero_loads()
        self.acc = ACCELERATOR_CLASSES.get(self.s.accelerator, ACCELERATOR_CLASSES["constant"])(self.s, self.layout)
        self.on_start(f_desc, s_desc)
        self.traffic()
        return f_desc, s_desc

    # the layout's parts under the names they had on the coupling
    names = property(lambda self: self.layout.names, doc="the structures, in the order of the packed vector")
    sizes = property(lambda self: self.layout.sizes, doc="the node count of each structure")
    scale = property(lambda self: self.layout.scale, doc="the length that makes a rotation a displacement in d")
    shapes = property(lambda self: self.layout.shapes, doc="the (x, theta) shapes of each structure")
    thickness = property(lambda self: self.layout.thickness, doc="the thinnest structure (m)")
    normals = property(lambda self: self.layout.normals, doc="the direction of each structure's normal load")
    plate_axes = property(lambda self: self.layout.axes, doc="a 3D plate's axes (rows e1, e2, n), global")

    @property
    def n_windows(self) -> int:
        return int(math.ceil(self.s.t_end / self.s.dt_structure - 1e-9))

    def window_span(self, w: int):
        """(start, length) of window ``w``: ``dt_structure`` each, except that when t_end is not
        a whole number of windows the last two share what is left equally, so that no window
        (and no fluid step in it) is a sliver (as coupler.runs.fluid.landing_dt for fluid runs)."""
        h, n = self.s.dt_structure, self.n_windows
        rest = self.s.t_end - (n - 1) * h
        if n >= 2 and w >= n - 2 and rest < h * (1.0 - 1e-9):
            half = 0.5 * (h + rest)
            return (n - 2) * h + (w - (n - 2)) * half, half
        return w * h, min(h, self.s.t_end - w * h)

    # --------------------------------------------------------------- windows
    @staticmethod
    def _result(handle, w, t, dt, data_in) -> dict:
        """One side's window: ``advance`` (the interface data) and the ``output()`` it produced,
        in one map (the view of the window records and ``on_window``)."""
        return merge_result(handle.advance(w, t, dt, data_in), handle.output())

    def run(self, progress=None):
        while self.window < self.n_windows:
            self.step_window()
            if progress is not None:
                progress(self)
        return self.records

    def step_window(self):
        """One window by the scheme, then its bookkeeping: the record, ``on_window``, the scheme's
        checks, a checkpoint when one is due; the new kinematics start the next window."""
        w = self.window
        t, dt = self.window_span(w)
        t0 = time.perf_counter()
        out = self.scheme.window(w, t, dt)
        fo, so = out.fluid, out.structure
        converged = self.scheme.converged(out)
        if not converged:
            self.scheme.nonconverged(w, t + dt, out)
        self.last_loads = fo["loads"]
        self.kin = self.scheme.next_kinematics(so["kinematics"])
        rec = WindowRecord(w, t + dt, int(fo["stats"].get("steps", 0)), int(so["stats"].get("steps", 0)),
                           out.iterations, float(out.residual), float(out.wall_fluid), float(out.wall_structure),
                           int(self.traffic()), time.perf_counter() - t0, int(converged),
                           self.layout.normal_load(fo["loads"]))
        rec.set_forces(fo.get("interface", {}), fo["loads"], self.layout.axes)
        self.records.append(rec)
        self.window += 1
        self.time = t + dt
        self.on_window(rec, fo, so)
        self.scheme.check(rec)
        if self.checkpointer is not None:
            self.checkpointer.after_window(self, bool(fo["stats"].get("checkpoint_exact", True)))
        return rec

    def _trusted(self, d, d_next, guess):
        """The implicit scheme's trust region around the predictor ``guess``: the step from ``d`` to
        ``d_next``, shortened where it leaves it (:meth:`~coupler.schemes.implicit.Implicit.trusted`)."""
        return self.scheme.trusted(d, d_next, guess)

    def _check_oscillation(self):
        """The explicit limit cycle of the records so far (:class:`~coupler.schemes.safeguards.
        OscillationCheck`), reported once: log and ``oscillation`` (results.h5)."""
        if self.oscillation is not None:
            return
        found = OscillationCheck.of(self.s).detect(self.records)
        if found is not None:
            self.oscillation = found
            log.warning("%s", found["message"])

    # --------------------------------------------------------------- checkpoints
    STATE = ("window", "time", "kin", "last_loads", "residuals", "acc", "records")

    def export_state(self) -> dict:
        """Everything needed to continue this run exactly: the coupler's and both participants' state."""
        st = {k: getattr(self, k) for k in self.STATE}
        st["fluid"] = self.fluid.export_state()
        st["structure"] = self.structure.export_state()
        return st

    def import_state(self, st: dict) -> None:
        for k in self.STATE:
            setattr(self, k, st[k])
        self.nonconverged = sum(1 for r in self.records if not getattr(r, "converged", 1))
        self.fluid.import_state(st["fluid"])
        self.structure.import_state(st["structure"])

    def finalize(self):
        out = {}
        for h in (self.fluid, self.structure):
            try:
                out[h.name] = h.finalize()
            except Exception as exc:  # a participant that is already gone
                out[h.name] = {"error": str(exc)}
        return out
