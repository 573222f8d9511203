"""Verification cases of the structure solver (``mpsfem verify`` lists them).

:func:`cases` returns a list of dicts ``{"case", "quantity", "reference", "computed",
"error", "tolerance", "pass"}``.  ``error`` is relative to ``|reference|``; where the
reference is zero (e.g. the tip of the full circle) it is the absolute error divided by the
natural scale of the quantity (stated in ``quantity``).  Runs in a few seconds.

References (docs/structure.md): closed-form cantilever deflections and frequencies,
the elastica table (Mattiasson 1981; ``structure_fem/reference/elastica_tipload_table.csv``), the
circular arc of a pure end moment, energy conservation of Newmark (1/4, 1/2) and the Rayleigh
damping ratio.
"""
from __future__ import annotations

import csv
import importlib.resources
import io
import math

import numpy as np

from .beam import Beam
from .loads import (TipForce, TipMoment, UniformPressure,
                    pressure_nodal_forces, resultant)
from .modal import cantilever_beta_L, damping_ratio, natural_frequencies
from .newmark import BeamSolver
from .static import solve_static

__all__ = ["cases", "elastica_table", "elastica_tip", "pure_moment_tip", "unit_beam",
           "energy_drift", "measured_damping_ratio", "peak_damping_ratio", "pressure_conservation"]


def _case(case, quantity, reference, computed, tolerance, scale=None):
    reference, computed = float(reference), float(computed)
    denom = abs(reference) if reference != 0.0 else (1.0 if scale is None else scale)
    err = abs(computed - reference) / denom
    ok = bool(math.isfinite(err) and err <= tolerance)
    return {"case": case, "quantity": quantity, "reference": reference,
            "computed": computed, "error": err, "tolerance": float(tolerance), "pass": ok}


def elastica_table():
    """The elastica reference table: dict of arrays ``k, w_over_L, u_over_L, theta_tip``
    (read with importlib.resources from this package's ``reference/`` folder)."""
    text = (importlib.resources.files("structure_fem") / "reference"
            / "elastica_tipload_table.csv").read_text()
    rows = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    reader = csv.DictReader(io.StringIO("\n".join(rows)))
    data = {}
    for row in reader:
        for k, v in row.items():
            data.setdefault(k.strip(), []).append(float(v))
    return {k: np.array(v) for k, v in data.items()}


def unit_beam(n_elements=20, geometry="corotational", slenderness=1000.0, **kw):
    """Beam along +x with ``L = 1``, ``EI = 1`` and ``L/h = slenderness`` (thin: the axial
    strain is negligible, as in the inextensible elastica), unit mass per length."""
    h = 1.0 / slenderness
    E = 12.0 / h**3
    return Beam(root=(0.0, 0.0), direction=(1.0, 0.0), length=1.0, thickness=h,
                density=1.0 / h, E=E, n_elements=n_elements, geometry=geometry, **kw)


def elastica_tip(ks, n_elements=30, steps_per_unit_k=1):
    """Tip ``(w/L, u/L, theta)`` of the co-rotational cantilever under a tip load of fixed
    direction (perpendicular to the undeformed axis) for each ``k = P L^2/EI`` in ``ks``
    (increasing), by static continuation from one ``k`` to the next."""
    beam = unit_beam(n_elements)
    out = []
    u = None
    k_prev = 0.0
    for k in ks:
        n = max(1, int(math.ceil((k - k_prev) * steps_per_unit_k)))
        for j in range(1, n + 1):
            kj = k_prev + (k - k_prev) * j / n
            u = solve_static(beam, TipForce((0.0, -kj)), n_steps=1, u0=u).u
        k_prev = k
        out.append((-u[-2], -u[-3], -u[-1]))
    return np.array(out)


def pure_moment_tip(phi, n_elements=40, n_steps=8):
    """Tip ``(u/L, w/L)`` under the end moment ``M = phi EI/L``."""
    beam = unit_beam(n_elements)
    res = solve_static(beam, TipMoment(phi), n_steps=n_steps)
    return -res.u[-3], res.u[-2]


def energy_drift(geometry="linear", n_periods=100, steps_per_period=50, amplitude=0.01,
                 n_elements=20):
    """Undamped free vibration from a static tip-load shape released at rest (Newmark
    1/4, 1/2).  Returns ``(max |E - E0| / E0, final |E - E0| / E0)``."""
    beam = unit_beam(n_elements, geometry, slenderness=100.0)
    f1 = natural_frequencies(beam, 1)[0][0]
    dt = 1.0 / f1 / steps_per_period
    u0 = solve_static(beam, TipForce((0.0, -3.0 * amplitude)), n_steps=4).u
    s = BeamSolver(beam)
    s.set_initial(u=u0)
    e0 = s.total_energy()
    dev = 0.0
    for _ in range(n_periods * steps_per_period):
        s.advance(dt)
        dev = max(dev, abs(s.total_energy() - e0) / e0)
    return dev, abs(s.total_energy() - e0) / e0


def measured_damping_ratio(alpha1, alpha2, geometry="linear", n_elements=20,
                           steps_per_period=200, n_periods=6, amplitude=1e-3):
    """Free decay of mode 1 with Rayleigh damping; damping ratio from the logarithmic
    decrement of the tip deflection peaks, ``zeta = delta / sqrt(4 pi^2 + delta^2)``.
    Returns ``(zeta_measured, zeta_formula)``."""
    beam = unit_beam(n_elements, geometry, slenderness=100.0, rayleigh=(alpha1, alpha2))
    f, phi = natural_frequencies(beam, 1)
    omega = 2 * math.pi * f[0]
    mode = phi[:, 0] / abs(phi[-2, 0]) * amplitude
    s = BeamSolver(beam)
    s.set_initial(u=mode)
    dt = 1.0 / f[0] / steps_per_period
    w = [s.u[-2]]
    for _ in range(n_periods * steps_per_period):
        s.advance(dt)
        w.append(s.u[-2])
    return peak_damping_ratio(np.array(w)), damping_ratio(beam, omega)


def peak_damping_ratio(x):
    """Damping ratio of a free decay ``x`` (samples) from the logarithmic decrement of its positive
    peaks (each refined by a parabola through it and its neighbours): delta = minus the slope of a
    straight line through log(peak), zeta = delta / sqrt(4 pi^2 + delta^2). NaN with fewer than 2 peaks."""
    peaks = []
    for i in range(1, len(x) - 1):
        if x[i] >= x[i - 1] and x[i] > x[i + 1] and x[i] > 0:
            y0, y1, y2 = x[i - 1], x[i], x[i + 1]
            den = y0 - 2 * y1 + y2
            off = 0.5 * (y0 - y2) / den if den != 0 else 0.0
            peaks.append(y1 - 0.25 * (y0 - y2) * off)
    if len(peaks) < 2:
        return float("nan")
    delta = -np.polyfit(np.arange(len(peaks)), np.log(np.array(peaks)), 1)[0]
    return delta / math.sqrt(4 * math.pi ** 2 + delta ** 2)


def pressure_conservation(n_elements=12, n_sub=4000, seed=3):
    """Total force and moment (about the root) of the consistent nodal forces of a linear
    face-pressure distribution on a curved beam, against the integral of the traction on
    the same chords (midpoint rule with ``n_sub`` points per element).  Returns
    ``(force_rel_error, moment_rel_error)``."""
    rng = np.random.default_rng(seed)
    nn = n_elements + 1
    s = np.linspace(0.0, 1.0, nn)
    x = np.stack([np.sin(1.3 * s) / 1.3, (1 - np.cos(1.3 * s)) / 1.3], axis=1)
    pl = rng.uniform(0.0, 2.0, nn)
    pr = rng.uniform(0.0, 2.0, nn)
    F = pressure_nodal_forces(x, pl, pr)
    Ftot, Mtot = resultant(x, F, about=x[0])
    xi = (np.arange(n_sub) + 0.5) / n_sub
    Fi = np.zeros(2)
    Mi = 0.0
    for e in range(n_elements):
        d = x[e + 1] - x[e]
        ln = float(np.hypot(*d))
        n = np.array([-d[1], d[0]]) / ln
        q = (1 - xi) * (pr[e] - pl[e]) + xi * (pr[e + 1] - pl[e + 1])
        pts = x[e][None] + xi[:, None] * d[None] - x[0][None]
        tr = q[:, None] * n[None] * (ln / n_sub)
        Fi += tr.sum(axis=0)
        Mi += float(np.sum(pts[:, 0] * tr[:, 1] - pts[:, 1] * tr[:, 0]))
    return (float(np.linalg.norm(Ftot - Fi) / np.linalg.norm(Fi)),
            abs(Mtot - Mi) / abs(Mi))


def cases():
    """All verification cases (list of dicts, see module docstring)."""
    out = []
    # --- static small deflection (linear beam, 10 elements; exact at the nodes)
    b = unit_beam(10, "linear")
    P, L, EI = 1e-3, b.length, b.EI
    w = -solve_static(b, TipForce((0.0, -P))).u[-2]
    out.append(_case("static tip load, linear beam, 10 el.", "tip deflection w [m]",
                     P * L**3 / (3 * EI), w, 0.005))
    q = 1e-3
    w = -solve_static(b, UniformPressure(q, face="left")).u[-2]
    out.append(_case("static uniform load, linear beam, 10 el.", "tip deflection w [m]",
                     q * L**4 / (8 * EI), w, 0.005))
    bc = unit_beam(20, "corotational")
    w = -solve_static(bc, TipForce((0.0, -P)), n_steps=1).u[-2]
    out.append(_case("static tip load k=1e-3, co-rotational beam, 20 el.",
                     "tip deflection w [m]", P * L**3 / (3 * EI), w, 0.005))
    w = -solve_static(bc, UniformPressure(q, face="left"), n_steps=1).u[-2]
    out.append(_case("static uniform load, co-rotational beam, 20 el.",
                     "tip deflection w [m]", q * L**4 / (8 * EI), w, 0.005))
    # --- natural frequencies
    f, _ = natural_frequencies(b20 := unit_beam(20, "linear", slenderness=100.0), 3,
                               kind="bending")
    bl = cantilever_beta_L(3)
    fa = bl**2 / (2 * math.pi) * math.sqrt(b20.EI / b20.mass_per_length)
    for i in range(3):
        out.append(_case(f"cantilever frequency f{i + 1}, 20 el.",
                         f"f{i + 1} [Hz] (beta L = {bl[i]:.6f})", fa[i], f[i], 0.01))
    seed = Beam(root=(0, 0), direction=(0, 1), length=3.0, thickness=0.15, density=2700.0,
                E=1e9, n_elements=60, rayleigh=(0.0, 0.025))
    fs, _ = natural_frequencies(seed, 2)
    out.append(_case("seed plate (L=3, h=0.15, E=1e9, rho=2700), 60 el.", "f1 [Hz]",
                     1.64, fs[0], 0.01))
    out.append(_case("seed plate (L=3, h=0.15, E=1e9, rho=2700), 60 el.", "f2 [Hz]",
                     10.3, fs[1], 0.01))
    # --- elastica (co-rotational, 30 elements)
    tab = elastica_table()
    sel = tab["k"] <= 10.0
    ks = tab["k"][sel]
    tips = elastica_tip(ks, n_elements=30)
    for j, k in enumerate(ks):
        if k in (1.0, 2.0, 5.0, 10.0) or k == ks[0]:
            out.append(_case(f"elastica tip load k={k:g}, 30 el.", "w/L",
                             tab["w_over_L"][sel][j], tips[j, 0], 0.005))
            out.append(_case(f"elastica tip load k={k:g}, 30 el.", "u/L",
                             tab["u_over_L"][sel][j], tips[j, 1], 0.005))
            out.append(_case(f"elastica tip load k={k:g}, 30 el.", "tip rotation [rad]",
                             tab["theta_tip"][sel][j], tips[j, 2], 0.005))
    # --- pure end moment (circular arc)
    for phi, label in ((0.5 * math.pi, "pi/2"), (math.pi, "pi"), (2 * math.pi, "2 pi")):
        u, w = pure_moment_tip(phi, n_elements=40)
        out.append(_case(f"pure end moment phi={label}, 40 el.", "u/L",
                         1 - math.sin(phi) / phi, u, 0.005))
        out.append(_case(f"pure end moment phi={label}, 40 el.", "w/L (error / L)",
                         (1 - math.cos(phi)) / phi, w, 0.005, scale=1.0))
    # --- energy
    dev, _ = energy_drift("linear", 100, 50)
    out.append(_case("undamped free vibration, linear beam, Newmark(1/4,1/2), 100 periods",
                     "max |E-E0|/E0 (error = drift, reference 0)", 0.0, dev, 1e-6,
                     scale=1.0))
    dev, _ = energy_drift("corotational", 100, 50, amplitude=0.02)
    out.append(_case("undamped free vibration, co-rotational beam (w0/L=0.02), 100 periods",
                     "max |E-E0|/E0 (bounded)", 0.0, dev, 0.01, scale=1.0))
    # --- Rayleigh damping
    zm, zf = measured_damping_ratio(0.05, 0.002)
    out.append(_case("Rayleigh damping, mode 1, linear beam", "damping ratio", zf, zm, 0.02))
    zm, zf = measured_damping_ratio(0.05, 0.002, geometry="corotational")
    out.append(_case("Rayleigh damping, mode 1, co-rotational beam", "damping ratio",
                     zf, zm, 0.02))
    # --- load mapping
    ef, em = pressure_conservation()
    out.append(_case("pressure -> nodal forces, curved beam", "total force (rel. error)",
                     0.0, ef, 1e-6, scale=1.0))
    out.append(_case("pressure -> nodal forces, curved beam", "total moment (rel. error)",
                     0.0, em, 1e-6, scale=1.0))
    return out


if __name__ == "__main__":  # pragma: no cover
    import time
    t0 = time.perf_counter()
    rows = cases()
    for r in rows:
        print(f"{'PASS' if r['pass'] else 'FAIL'}  {r['case']:<62s} {r['quantity']:<40s} "
              f"ref {r['reference']:<12.6g} got {r['computed']:<12.6g} "
              f"err {r['error']:.2e} (tol {r['tolerance']:.1e})")
    print(f"{sum(r['pass'] for r in rows)}/{len(rows)} passed in "
          f"{time.perf_counter() - t0:.1f} s")
