"""The interface of a coupling scheme: one class per scheme (as preCICE has), chosen by name.

A scheme decides who advances when, with which interface data, within one window; the
:class:`~coupler.schemes.coupling.Coupling` facade holds the run (the handles, the window counter,
the kinematics, the records, the checkpoints) and asks its scheme for each window:

* :meth:`Scheme.window` takes the window ``[t, t + dt]`` and returns a
  :class:`~coupler.schemes.safeguards.WindowResult`;
* :meth:`Scheme.converged` says whether that result is accepted as converged, and
  :meth:`Scheme.nonconverged` what happens when it is not (count, log, stop);
* :meth:`Scheme.next_kinematics` gives the kinematics the next window starts from;
* :meth:`Scheme.check` looks at the window's record once it is written (explicit: the added-mass
  instability and the oscillation checks).

A scheme reads the interface data only through the coupling's
:class:`~coupler.schemes.layout.InterfaceLayout`, never by their shape: it does not know beam from
plate or 2D from 3D. The table name -> class is :data:`coupler.schemes.coupling.SCHEME_CLASSES`.
"""
from __future__ import annotations

from .safeguards import WindowResult


class Scheme:
    """A coupling scheme of the coupling ``coupling`` (the facade: its settings ``s``, handles
    ``fluid`` and ``structure``, kinematics ``kin``, loads ``last_loads``, ``layout`` and counters)."""

    name = ""

    def __init__(self, coupling):
        self.c = coupling

    def window(self, w: int, t: float, dt: float) -> WindowResult:
        """Take window ``w``, ``[t, t + dt]``: both participants advanced to its end."""
        raise NotImplementedError

    def converged(self, result: WindowResult) -> bool:
        """Whether ``result`` is a converged window."""
        return True

    def nonconverged(self, w: int, t_end: float, result: WindowResult) -> None:
        """A window that did not converge: count it, report it, stop the run where the settings say so."""

    def next_kinematics(self, kinematics: dict) -> dict:
        """The structure's kinematics as the next window starts from them."""
        return kinematics

    def check(self, record) -> None:
        """After window ``record.window`` is recorded: stop the run (or report) what went wrong in it."""
