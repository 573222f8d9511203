"""The Kleefsman et al. (2005) / SPHERIC Test 2 dam break against a box (scene kleefsman_box_3d): the
shipped MARIN record and its column mapping, the water-height gauge read from particle frames, and the
`mpsfem verify` cases (the coarse one in CI, the fine one under -m slow)."""
import numpy as np
import pytest

from mpsfem import analysis, verify


def test_reference_record_is_the_subsampled_marin_series_with_h1_h3_by_position():
    ref = analysis.kleefsman_reference()
    assert sorted(ref) == sorted(["t", *(f"P{i}" for i in range(1, 9)), "H1", "H2", "H3", "H4"])
    t = ref["t"]
    assert len(t) == 1200 and t[0] < 1e-4 and 5.99 < t[-1] <= 6.0
    assert np.all(np.diff(t) > 0.0049) and np.all(np.diff(t) < 0.0051)
    assert ref["H4"][0] == pytest.approx(0.5467, abs=1e-4)  # the reservoir at rest, nominal 0.55 m
    # the front reaches the gauges in the order of their distance from the gate: H3 (0.504 m), H2, then H1
    # (behind the box): the file's H1 and H3 labels are swapped back to the positions of SPHERIC Fig. 6
    arrive = {g: analysis.first_crossing(t, ref[g], 0.02) for g in ("H1", "H2", "H3")}
    assert 0.19 < arrive["H3"] < 0.25 < 0.33 < arrive["H2"] < 0.40 < 0.85 < arrive["H1"] < 0.95
    assert np.argmax(ref["P1"]) == np.argmin(np.abs(t - 0.415))  # the impact peak of the front face


def test_gauge_height_is_the_top_of_the_column_standing_on_the_floor():
    l0 = 0.1
    col = np.array([[0.0, 0.0, z] for z in (0.05, 0.15, 0.25)])
    jet = np.array([[0.02, 0.0, 0.7], [0.0, 0.03, 0.8]])        # above an air gap of more than 2 l0
    far = np.array([[0.5, 0.5, 0.05], [0.5, 0.5, 0.15]])         # outside the gauge's radius
    pos = np.concatenate([col, jet, far])
    kind = np.zeros(len(pos), np.int8)
    assert analysis.gauge_height(pos, kind, l0, (0.0, 0.0), 0.0) == pytest.approx(0.30)
    kind[2] = 1                                                  # a wall particle is not water
    assert analysis.gauge_height(pos, kind, l0, (0.0, 0.0), 0.0) == pytest.approx(0.20)
    assert analysis.gauge_height(pos[3:5], kind[3:5], l0, (0.0, 0.0), 0.0) == 0.0  # water only in the air
    assert analysis.gauge_height(pos, np.zeros(len(pos), np.int8), l0, (2.0, 2.0), 0.0) == 0.0  # dry


def test_first_crossing_interpolates_and_says_never():
    t = np.array([0.0, 1.0, 2.0])
    assert analysis.first_crossing(t, [0.0, 1.0, 3.0], 2.0) == pytest.approx(1.5)
    assert np.isnan(analysis.first_crossing(t, [0.0, 1.0, 0.5], 2.0))


def test_verify_kleefsman_box_3d_coarse_against_the_marin_record():
    rows = verify.case_kleefsman_box_3d()
    assert len(rows) == 7
    for r in rows:
        assert r["pass"], r


@pytest.mark.slow
def test_verify_kleefsman_box_3d_fine():
    for r in verify.case_kleefsman_box_3d_fine():
        assert r["pass"], r
