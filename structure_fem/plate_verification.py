"""Verification cases of the Mindlin-Reissner plate (:mod:`structure_fem.plate`).

:func:`cases` returns rows in the format of :func:`structure_fem.verification.cases`
(``case, quantity, reference, computed, error, tolerance, pass``) plus ``mesh``.  Runs in about a
second.  References:

* cantilever strip, ``nu = 0``, uniform pressure ``q``: the Euler-Bernoulli tip deflection
  ``q a^4 / (8 E I / b)`` (the plate bends as a beam when ``nu = 0``);
* clamped square plate, uniform load, ``nu = 0.3``: ``w_c = 0.00126 q a^4 / D`` (Timoshenko &
  Woinowsky-Krieger 1959, *Theory of Plates and Shells*, table 35);
* simply supported square plate: ``w_c = 0.00406 q a^4 / D`` (Navier's series, ibid., table 8);
* cantilever strip, ``nu = 0``: the first Euler-Bernoulli bending frequency
  ``f_1 = 1.875104^2 / (2 pi a^2) sqrt(E I / (rho A))`` (e.g. Blevins 1979, table 8-1);
* cantilever (C-F-F-F) square plate, ``nu = 0.3``: ``lambda = omega a^2 sqrt(rho h / D)`` = 3.492,
  8.525, 21.43 (Leissa 1969, *Vibration of Plates*, NASA SP-160);
* Newmark (1/4, 1/2) free vibration of the strip's first mode: the period against ``1/f_1`` of the
  same mesh, the energy drift, and with Rayleigh damping the decay rate against ``zeta omega``;
* the membrane (:mod:`structure_fem.membrane`) of a strip 2 m x 0.2 m, ``nu = 0``, clamped at ``x = 0``:
  an end couple in its plane, ``v(a) = M a^2 / (2 E I)``, ``I = h b^3 / 12`` (exact for the elasticity
  solution, and for the element); an end shear ``P``, Timoshenko's ``P a^3 / (3 E I) + P a / (k G A)``,
  ``k = 5/6``; the axial frequency of the clamped-free bar, ``sqrt(E / rho) / (4 a)``.
"""
from __future__ import annotations

import math

import numpy as np

from .membrane import Membrane
from .plate import Plate
from .plate_dynamics import PlateSolver
from .verification import _case

__all__ = ["cases", "cantilever_strip", "free_vibration", "LEISSA_CFFF"]

ALL_EDGES = ("x0", "x1", "y0", "y1")
#: Leissa (1969): C-F-F-F square plate, nu = 0.3, lambda = omega a^2 sqrt(rho h / D), modes 1-3.
LEISSA_CFFF = (3.492, 8.525, 21.43)


def cantilever_strip(nx=20, ny=2, nu=0.0, a=1.0, b=0.1, h=0.01, rayleigh=(0.0, 0.0)):
    """A thin cantilever strip clamped at ``x = 0`` (E = 1 GPa, rho = 1000 kg/m^3)."""
    return Plate(a=a, b=b, thickness=h, E=1.0e9, nu=nu, density=1000.0, nx=nx, ny=ny, clamped=("x0",),
                 rayleigh=rayleigh)


def free_vibration(plate, n_per_period=100, periods=5, amplitude=1e-3):
    """Newmark free vibration from the first mode (peak ``w`` = ``amplitude``): returns
    ``(f1, T, drift, rate)``: the mode's frequency [Hz], the period measured from the downward zero
    crossings of the modal coordinate, the largest relative change of the energy and the decay rate
    of the modal coordinate's peaks (least squares on their logarithm; parabolic peak times)."""
    f, phi = plate.natural_frequencies(1)
    mode = phi[:, 0]
    s = PlateSolver(plate)
    s.set_initial(u=amplitude * mode / np.abs(mode[0::3]).max())
    dt = 1.0 / (f[0] * n_per_period)
    Mphi = plate.M @ mode
    q, e = [mode @ (plate.M @ s.u)], [s.total_energy()]
    for _ in range(n_per_period * periods):
        s.advance(dt)
        q.append(Mphi @ s.u)
        e.append(s.total_energy())
    q, e = np.array(q), np.array(e)
    t = dt * np.arange(len(q))
    k = np.flatnonzero((q[:-1] > 0) & (q[1:] <= 0))
    tc = t[k] + dt * q[k] / (q[k] - q[k + 1])
    T = float(np.mean(np.diff(tc)))
    pk = np.flatnonzero((q[1:-1] >= q[:-2]) & (q[1:-1] > q[2:])) + 1
    y0, y1, y2 = q[pk - 1], q[pk], q[pk + 1]
    d = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    rate = -float(np.polyfit(t[pk] + d * dt, np.log(y1 - 0.25 * (y0 - y2) * d), 1)[0])
    return float(f[0]), T, float(np.max(np.abs(e / e[0] - 1.0))), rate


def _centre(plate, q=1.0):
    return plate.deflection_at(plate.solve_static(plate.pressure_load(q)), [[0.5 * plate.a, 0.5 * plate.b]])[0]


def cases():
    """The plate's verification rows (see the module docstring)."""
    out = []
    p = cantilever_strip(16, 2, b=0.2)
    w = float(np.mean(p.solve_static(p.pressure_load(1.0))[3 * p.edge_nodes("x1")]))
    row = _case("plate cantilever strip static (nu = 0)", "tip w / (q a^4 / (8 E I / b))",
                p.a**4 / (8.0 * p.E * p.thickness**3 / 12.0), w, 0.01)
    out.append({**row, "mesh": "16 x 2, h/a = 0.01"})
    p = Plate(a=1.0, b=1.0, thickness=0.001, E=1.0e9, nu=0.3, nx=32, ny=32, clamped=ALL_EDGES)
    row = _case("plate clamped square static", "centre w D / (q a^4)", 0.00126, _centre(p) * p.D, 0.01)
    out.append({**row, "mesh": "32 x 32, h/a = 0.001"})
    p = Plate(a=1.0, b=1.0, thickness=0.001, E=1.0e9, nu=0.3, nx=16, ny=16, clamped=(),
              simply_supported=ALL_EDGES)
    row = _case("plate simply supported square static", "centre w D / (q a^4)", 0.00406, _centre(p) * p.D, 0.01)
    out.append({**row, "mesh": "16 x 16, h/a = 0.001"})
    p = cantilever_strip(20, 2)
    f1 = p.natural_frequencies(1)[0][0]
    EI, rhoA = p.E * p.b * p.thickness**3 / 12.0, p.density * p.b * p.thickness
    f_eb = 1.875104**2 / (2 * math.pi * p.a**2) * math.sqrt(EI / rhoA)
    out.append({**_case("plate cantilever strip f1 (nu = 0)", "f1 [Hz], Euler-Bernoulli", f_eb, f1, 0.01),
                "mesh": "20 x 2, h/a = 0.01"})
    p = Plate(a=1.0, b=1.0, thickness=0.01, E=1.0e9, nu=0.3, density=1000.0, nx=32, ny=32, clamped=("x0",))
    f = p.natural_frequencies(3, method="sparse")[0]
    lam = 2 * math.pi * f * p.a**2 * math.sqrt(p.density * p.thickness / p.D)
    for k in range(3):
        row = _case("plate CFFF square (Leissa 1969)", f"lambda_{k + 1} = omega a^2 sqrt(rho h/D)",
                    LEISSA_CFFF[k], lam[k], 0.01)
        out.append({**row, "mesh": "32 x 32, h/a = 0.01"})
    f1, T, drift, _ = free_vibration(cantilever_strip(20, 2))
    out.append({**_case("plate Newmark free vibration", "period T f1 (dt = T/100)", 1.0, T * f1, 0.01),
                "mesh": "20 x 2"})
    out.append({**_case("plate Newmark free vibration", "energy drift (scale: E0)", 0.0, drift, 1e-7, scale=1.0),
                "mesh": "20 x 2"})
    omega = 2 * math.pi * f1
    pd = cantilever_strip(20, 2, rayleigh=(0.02 * omega, 0.02 / omega))
    _, _, _, rate = free_vibration(pd, periods=6)
    out.append({**_case("plate Newmark Rayleigh decay", "decay rate / omega vs zeta = 0.02",
                        pd.damping_ratio(omega), rate / omega, 0.02), "mesh": "20 x 2"})
    out += membrane_cases()
    return out


def membrane_cases():
    """The membrane rows of :func:`cases` (module docstring)."""
    a, b, h, E, rho = 2.0, 0.2, 0.01, 1.0e9, 7800.0
    out = []
    I_b = h * b**3 / 12.0
    for nx, ny in ((10, 1), (40, 4)):
        m = Membrane(Plate(a=a, b=b, thickness=h, E=E, nu=0.0, density=rho, nx=nx, ny=ny, clamped=("x0",)))
        edge = m.plate.edge_nodes("x1")
        # the couple M = 1 as the consistent loads of sigma_xx h
        F = m.edge_traction("x1", lambda x, y: (-(y - b / 2) / I_b * h, 0.0))
        v = m.displacement_at(m.solve_static(F), [[a, b / 2]])[0, 1]
        mesh = f"{nx} x {ny}"
        out.append({**_case("membrane end couple (nu = 0)", "tip v / (M a^2 / (2 E I))", 1.0,
                            v / (a**2 / (2 * E * I_b)), 1e-6), "mesh": mesh})
        F = np.zeros(m.ndof)
        F[2 * edge + 1] = 1.0 / len(edge)
        v = m.solve_static(F)[2 * edge + 1].mean()
        tim = a**3 / (3 * E * I_b) + a / (5.0 / 6.0 * E / 2.0 * b * h)
        out.append({**_case("membrane end shear (nu = 0)", "tip v / Timoshenko", 1.0, v / tim, 0.01), "mesh": mesh})
    m = Membrane(Plate(a=a, b=b, thickness=h, E=E, nu=0.0, density=rho, nx=40, ny=2, clamped=("x0",)))
    f, V = m.natural_frequencies(6)
    f = f[int(np.argmax([np.linalg.norm(V[0::2, j]) / np.linalg.norm(V[:, j]) for j in range(V.shape[1])]))]
    out.append({**_case("membrane clamped-free bar f1 (nu = 0)", "axial f1 [Hz] vs sqrt(E/rho)/(4a)",
                        math.sqrt(E / rho) / (4 * a), f, 0.005), "mesh": "40 x 2"})
    return out


if __name__ == "__main__":      # pragma: no cover
    for r in cases():
        print(f"{r['case']:40s} {r['quantity']:40s} ref {r['reference']:.6g} got {r['computed']:.6g} "
              f"err {r['error']:.2e} {'ok' if r['pass'] else 'FAIL'}  [{r['mesh']}]")
