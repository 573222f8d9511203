"""Accelerators of the implicit coupling: the update of the interface displacement d.

Each takes the iterate d and the structure's answer d~ = S(F(d)) and returns the next iterate
(docs/coupling.md, eqs. 11-16 of the coupling); one class per method, as preCICE keeps them:

* :class:`Aitken`: Aitken's dynamic relaxation (Kuettler & Wall 2008), one factor per field;
* :class:`IQNILS`: interface quasi-Newton, inverse Jacobian from a least-squares model
  (Degroote, Bathe & Vierendeels 2009) with the QR2 filter (Haelterman et al. 2016);
* :class:`Constant`: constant under-relaxation.

``reset()`` starts a window, ``forget()`` drops what was learnt after an iterate a solver could
not take, ``update(d, d_tilde)`` returns the next d. Their state is part of a checkpoint
(coupler/io/checkpoint.py lists these classes).
"""
from __future__ import annotations

import math

import numpy as np


class Aitken:
    """Aitken's dynamic relaxation (Kuettler & Wall 2008), one factor per field.

    For each group g of interface unknowns, given by an orthonormal basis P_g (the normal
    displacement, the tangential displacement and the rotation of each structure), the
    relaxation factor follows
    omega_k = -omega_{k-1} (P r_{k-1}).(P (r_k - r_{k-1})) / |P (r_k - r_{k-1})|^2 and
    d_{k+1} = d_k + sum_g omega_g P_g P_g^T r_k; with ``groups=None`` one factor for all
    unknowns (the textbook method). One factor must stay below 2 / (1 + lambda_max) of the
    strongest added-mass mode, and the unknowns the fluid barely feels (rotations, axial
    motion) then converge by only 1 - omega an iteration; a factor per field lets each go at
    its own rate (measured on the toy, docs/coupling.md). A factor computed from a difference
    at round-off level (|P dr|^2 <= 1e-20 |P r|^2) or one that is not finite keeps the last one.
    """

    def __init__(self, omega0, groups=None):
        self.omega0 = omega0
        self.groups = groups
        self.reset()

    def reset(self):
        self.prev_r = None
        self.omega = self.omega0
        self.omegas = [self.omega0] * (len(self.groups) if self.groups else 1)

    def forget(self):
        """Drop what was learnt in this window (after an iterate that a solver could not take)."""
        self.reset()

    def _parts(self, r):
        if not self.groups:
            return [r]
        return [P.T @ r for P in self.groups]

    def update(self, d, d_tilde):
        r = d_tilde - d
        parts = self._parts(r)
        if self.prev_r is not None:
            for g, (rp, rc) in enumerate(zip(self._parts(self.prev_r), parts)):
                dr = rc - rp
                den = float(dr @ dr)
                if den > 0.0 and den > 1e-20 * float(rc @ rc):
                    w = -self.omegas[g] * float(rp @ dr) / den
                    if math.isfinite(w):
                        self.omegas[g] = w
        self.prev_r = r
        self.omega = self.omegas[0]
        if not self.groups:
            return d + self.omegas[0] * r
        out = d.copy()
        for P, w, rg in zip(self.groups, self.omegas, parts):
            out += w * (P @ rg)
        return out


def _filtered_qr(V, eps):
    """QR of the columns of V (newest first) with the QR2 filter of Haelterman et al. (2016).

    A column whose part orthogonal to the columns kept before it is below ``eps`` times its
    own norm is dropped (it adds no new direction, only noise). Returns (Q, R, kept indices)."""
    qs, rs, kept = [], [], []
    for j in range(V.shape[1]):
        v = V[:, j].copy()
        nv = float(np.linalg.norm(v))
        if nv == 0.0:
            continue
        col = np.zeros(len(qs) + 1)
        for _ in range(2):  # Gram-Schmidt twice ("twice is enough") for orthogonality
            for i, q in enumerate(qs):
                a = float(q @ v)
                v -= a * q
                col[i] += a
        nr = float(np.linalg.norm(v))
        if nr < eps * nv:
            continue
        col[-1] = nr
        qs.append(v / nr)
        rs.append(col)
        kept.append(j)
    k = len(qs)
    R = np.zeros((k, k))
    for j, col in enumerate(rs):
        R[:len(col), j] = col
    Q = np.stack(qs, axis=1) if qs else np.zeros((V.shape[0], 0))
    return Q, R, kept


class IQNILS:
    """Interface quasi-Newton with inverse Jacobian from a least-squares model (IQN-ILS).

    With the columns V = [r_{i+1} - r_i], W = [d~_{i+1} - d~_i] of this window's
    iterations (newest first) and of the last ``reuse`` windows, solve min |V c + r_k| and
    set d_{k+1} = d~_k + W c; without columns yet, relax with omega0 (Degroote, Bathe &
    Vierendeels 2009; reuse of earlier windows as in their IQN-ILS(q)). The least-squares
    problem is solved through a QR decomposition that drops nearly dependent columns
    (drop tolerance ``filter``; the QR2 filter of Haelterman, Bogaers, Scheufele, Uekermann
    & Mehl 2016), which keeps reused columns from making the model singular.

    Safeguard: when an iterate's residual exceeds ``growth`` times the smallest one of the
    window while the model that produced it used columns of earlier windows, those columns
    (which no longer fit, e.g. at the start of an impact) are dropped and the model goes on
    with this window's own secants. The secant of the bad iterate itself is kept: it is what
    teaches the model the strong added-mass direction. (Dropping it and relaxing again from
    the best iterate, the rule of commit 381e048, repeats the same diverging step whenever one
    relaxation already overshoots, i.e. at added-mass ratios above about 2 / omega0.)
    """

    def __init__(self, omega0, columns=50, reuse=8, filter=1e-3, growth=2.0):
        self.omega0 = omega0
        self.columns = columns
        self.reuse = reuse
        self.filter = filter
        self.growth = growth
        self.history = []  # (V, W) column lists of earlier windows
        self.V, self.W = [], []
        self.prev = None
        self.best = math.inf
        self.used_history = False
        self.dropped = 0  # how often the reused columns were dropped

    def reset(self):
        if self.V:
            self.history.append((self.V, self.W))
            self.history = self.history[-self.reuse:] if self.reuse > 0 else []
        self.V, self.W = [], []
        self.prev = None
        self.best = math.inf
        self.used_history = False

    def forget(self):
        """Drop the whole model, this window's secants and the reused ones (after a failed iterate)."""
        self.V, self.W = [], []
        self.history = []
        self.prev = None
        self.used_history = False

    def update(self, d, d_tilde):
        r = d_tilde - d
        rn = float(np.linalg.norm(r))
        if self.prev is not None:
            pr, pd = self.prev
            self.V.append(r - pr)
            self.W.append(d_tilde - pd)
        self.prev = (r, d_tilde)
        if self.used_history and rn > self.growth * self.best:
            self.history = []
            self.dropped += 1
        self.best = min(self.best, rn)
        V = self.V[::-1]
        W = self.W[::-1]
        own = len(V)
        for hv, hw in reversed(self.history):
            V = V + hv[::-1]
            W = W + hw[::-1]
        V, W = V[: self.columns], W[: self.columns]
        self.used_history = False
        if not V:
            return d + self.omega0 * r
        Q, R, kept = _filtered_qr(np.stack(V, axis=1), self.filter)
        if not kept:
            return d + self.omega0 * r
        self.used_history = any(j >= own for j in kept)
        c = np.linalg.solve(R, -(Q.T @ r))
        return d_tilde + np.stack([W[j] for j in kept], axis=1) @ c


class Constant:
    """Constant under-relaxation: d_{k+1} = d_k + omega0 (d~_k - d_k)."""

    def __init__(self, omega0):
        self.omega = omega0

    def reset(self):
        pass

    def forget(self):
        pass

    def update(self, d, d_tilde):
        return d + self.omega * (d_tilde - d)
