"""One row of a ``mpsfem verify`` table: a reference against a computed value, with its tolerance.

Shared by the fluid and structure cases (mpsfem/verify.py) and the coupled ones
(mpsfem/verify_coupled.py), which verify.py gathers: neither imports the other's cases back.
"""
from __future__ import annotations

import math


def row(case, quantity, reference, computed, tolerance, relative=True):
    reference = float(reference)
    computed = float(computed)
    if relative and reference != 0:
        err = abs(computed - reference) / abs(reference)
    else:
        err = abs(computed - reference)
    ok = bool(math.isfinite(err) and err <= tolerance)
    return {"case": case, "quantity": quantity, "reference": reference, "computed": computed,
            "error": err, "tolerance": float(tolerance), "pass": ok}
