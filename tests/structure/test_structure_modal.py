"""Natural frequencies of the cantilever."""
import math

import numpy as np
import pytest

import structure_fem as sf
from structure_fem.verification import unit_beam

BETA_L = [1.875104, 4.694091, 7.854757]


@pytest.mark.parametrize("geometry", ["linear", "corotational"])
def test_first_three_frequencies_20_elements(geometry):
    b = unit_beam(20, geometry, slenderness=100.0)
    f, modes = sf.natural_frequencies(b, 3, kind="bending")
    fa = np.array(BETA_L) ** 2 / (2 * math.pi * b.length**2) * math.sqrt(b.EI / b.mass_per_length)
    np.testing.assert_allclose(f, fa, rtol=0.01)
    # mass-normalised modes
    M = sf.assembly.band_to_dense(b.M_band)
    np.testing.assert_allclose(modes.T @ M @ modes, np.eye(3), atol=1e-8)


def test_cantilever_beta_L_roots():
    np.testing.assert_allclose(sf.modal.cantilever_beta_L(3), BETA_L, atol=1e-6)


def test_seed_plate_frequencies_and_damping():
    b = sf.Beam(root=(0, 0), direction=(0, 1), length=3.0, thickness=0.15, density=2700.0,
                E=1e9, n_elements=60, rayleigh=(0.0, 0.025))
    f, _ = sf.natural_frequencies(b, 2)
    assert f[0] == pytest.approx(1.64, rel=0.005)
    assert f[1] == pytest.approx(10.3, rel=0.005)
    z = [sf.damping_ratio(b, 2 * math.pi * fi) for fi in f]
    assert z[0] == pytest.approx(0.13, abs=0.005)
    assert z[1] == pytest.approx(0.81, abs=0.005)


def test_bending_filter_skips_axial_mode():
    """A stubby beam has its first axial mode below the 3rd bending mode."""
    b = sf.Beam(direction=(1, 0), length=1.0, thickness=0.2, density=1000.0, E=1e9,
                n_elements=20)
    f_all, _ = sf.natural_frequencies(b, 4)
    f_b, _ = sf.natural_frequencies(b, 3, kind="bending")
    f_axial = math.sqrt(b.E / b.density) / (4 * b.length)
    assert np.min(np.abs(f_all - f_axial)) / f_axial < 0.01
    assert np.min(np.abs(f_b - f_axial)) / f_axial > 0.05
