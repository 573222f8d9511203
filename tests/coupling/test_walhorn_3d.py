"""The Walhorn obstacle in 3D (mpsfem/verify_coupled.py): the column and the obstacle extruded across a
narrow tank (frictionless side walls, the obstacle a clamped plate across the width) against the 2D scene at
the same spacing, dt and span, both structures geometrically linear. The coarse case (l0 = 0.006 m, 4
particles across, to 0.26 s) runs in about a minute; the wide one (32 particles across, 0.192 m, at
l0 = 0.006 m) is slow. In the narrow tank the 3D impact comes a few ms late: the delay is the side walls'
(4.5, 2, 0.5, 0 ms with 4, 8, 16, 32 particles across, measured), and in the wide tank the unshifted
histories agree within 5 %. (At l0 = 0.004 m, 4 across, to 0.3 s the shifted histories differ by 6.9 %,
measured: in so narrow a tank the side walls do more than delay; docs/validation.md.)"""
import pytest

from mpsfem.verify_coupled import case_walhorn_obstacle_3d, case_walhorn_obstacle_3d_wide


def _check(rows, peak_2d):
    assert all(r["pass"] for r in rows), rows
    peak, t_peak, arrival, shifted = rows
    assert peak["reference"] == pytest.approx(peak_2d, rel=0.01)        # the 2D run itself
    assert peak["error"] <= 0.05 and t_peak["error"] <= 0.05
    assert 0.0 < arrival["computed"] - arrival["reference"] <= 0.006      # 3D arrives 2.5-4.5 ms later
    assert shifted["computed"] <= 0.05


def test_walhorn_obstacle_3d_coarse_reproduces_the_2d_corner_history():
    """Measured: 2D peak 39.39 mm at 0.222 s, 3D 38.64 mm (-1.9 %) at 0.229 s; 3D delayed 4.5 ms, then the
    histories within 3.2 % of the 2D peak (unshifted: 12.5 %, on the steep rise)."""
    _check(case_walhorn_obstacle_3d(), 0.03939)


@pytest.mark.slow
def test_walhorn_obstacle_3d_wide_reproduces_the_2d_corner_history_unshifted():
    """Measured: 2D peak 39.39 mm at 0.222 s, 3D 40.70 mm (+3.3 %) at 0.223 s; the unshifted histories within
    4.7 % of the 2D peak (16 particles across: 5.7 %, 8: 8.1 %, 4: 12.5 %)."""
    rows = case_walhorn_obstacle_3d_wide()
    assert all(r["pass"] for r in rows), rows
    peak, t_peak, unshifted = rows
    assert peak["reference"] == pytest.approx(0.03939, rel=0.01)
    assert unshifted["computed"] <= 0.05
