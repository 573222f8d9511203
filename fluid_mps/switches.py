"""The discrete decisions of one MPS step, recorded once and replayed.

Three choices of a step are yes-or-no functions of the particle positions: the
free-surface flags (eq. 10 with the number-density test), the dry structure
particles and the pairs the collision model acts on. A particle at a threshold
flips under a change of its position as small as an implicit coupling's
correction of the interface motion, and each flip moves the interface load by a
finite amount: the fluid's response to the interface displacement is then not
smooth, and no quasi-Newton iteration converges below the size of those jumps.

A :class:`StepSwitches` passed to :meth:`fluid_mps.MPSSolver.step` records the
step's decisions the first time (keyed by particle id, so that any reordering of
the particles is harmless) and imposes them when the same step is evaluated
again from the same state: within the re-iterations of one coupling window the
fluid's response is then a smooth function of the interface motion. A flag that
would flip between two such iterations is one at its threshold, where either
value is the model's own.

The clamp of negative pressures to zero (``negative_pressure = "clamp"``) is a kink, not a jump,
and is decided again in every evaluation: a recorded clamp set would keep, in the re-iterations,
the tension of particles that went negative only there (measured: the settled load of a plate
wet on one side fell by 1 %).
"""
from __future__ import annotations

import numpy as np


class StepSwitches:
    """The free-surface flags, dry structure particles and colliding pairs of one step.

    Empty until the step that receives it records them (:attr:`recorded` false); a
    later step given the same object uses them instead of deciding again.
    """

    __slots__ = ("surface_by_id", "dry_by_id", "pairs", "stride")

    def __init__(self):
        self.surface_by_id = None
        self.dry_by_id = None
        self.pairs = np.zeros(0, np.int64)  # sorted keys id_i * stride + id_j (fluid_mps.operators.close_pairs)
        self.stride = 0

    @property
    def recorded(self) -> bool:
        return self.surface_by_id is not None

    @staticmethod
    def stride_of(ids) -> int:
        """The key stride of pairs of particles with these ids (larger than every id)."""
        return int(ids.max()) + 1 if len(ids) else 1

    def surface(self, ids, computed):
        """The free-surface flags of particles ``ids``: the recorded ones, or ``computed`` (then recorded)."""
        self.surface_by_id, flags = _kept(self.surface_by_id, ids, computed)
        return flags

    def dry(self, ids, computed):
        """The dry-structure mask of particles ``ids``, like :meth:`surface`."""
        self.dry_by_id, flags = _kept(self.dry_by_id, ids, computed)
        return flags


def _kept(by_id, ids, computed):
    """(the record by id, the flags of ``ids``): ``by_id`` and its flags where it holds every id of
    ``ids``, else a new record of ``computed`` and ``computed`` itself."""
    if by_id is not None and _covers(by_id, ids):
        return by_id, by_id[ids]
    return _by_id(ids, computed), computed


def _covers(by_id, ids) -> bool:
    return not len(ids) or int(ids.max()) < len(by_id)


def _by_id(ids, flags):
    out = np.zeros(StepSwitches.stride_of(ids), dtype=np.bool_)
    out[ids] = flags
    return out
