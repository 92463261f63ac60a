"""Local hexatic order and area fraction on synthetic packings of known structure."""
from __future__ import annotations

import numpy as np
import pytest

from analysis.physics.packing import area_fraction, hexatic_order, psi6_mean


def triangular_lattice(nx=20, nz=12, a=0.005):
    i, j = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    x = a * (i + 0.5 * (j % 2))
    z = a * np.sqrt(3) / 2 * j
    return x.ravel(), z.ravel()


def test_triangular_lattice_is_perfectly_hexatic_inside():
    x, z = triangular_lattice(40, 40)
    a = 0.005
    psi = hexatic_order(x, z)
    interior = (x > x.min() + 1.5 * a) & (x < x.max() - 1.5 * a) & (z > z.min() + 1.5 * a) & (z < z.max() - 1.5 * a)
    np.testing.assert_allclose(psi[interior], 1.0, atol=1e-5)
    assert psi6_mean(x, z) > 0.9  # the edges of a large crystal lower the mean only a little


def test_finite_pile_is_not_wrapped_by_the_periodic_box():
    x, z = triangular_lattice()
    psi = hexatic_order(x, z)
    corner = np.argmin(x + z)
    # a corner grain has neighbours only on one side: a wrapped box would complete its environment
    assert psi[corner] < 0.9


def test_random_gas_is_disordered():
    rng = np.random.default_rng(5)
    x, z = rng.uniform(0, 0.1, 500), rng.uniform(0, 0.1, 500)
    assert psi6_mean(x, z) < 0.5


def test_hexatic_order_is_invariant_under_rotation_and_shift():
    x, z = triangular_lattice()
    c, s = np.cos(0.3), np.sin(0.3)
    np.testing.assert_allclose(hexatic_order(c * x - s * z + 1.0, s * x + c * z - 2.0),
                               hexatic_order(x, z), atol=1e-4)


def test_area_fraction_of_close_packed_disks():
    a = 0.005
    x, z = triangular_lattice(30, 30, a)
    frac = area_fraction(x, z, np.full(x.size, a / 2), (0.03, 0.1, 0.03, 0.09))
    assert frac == pytest.approx(np.pi / (2 * np.sqrt(3)), abs=0.01)  # 0.9069


def test_area_fraction_of_one_disk_in_a_window():
    x, z = np.array([0.0] + [1.0] * 7), np.array([0.0] + [1.0 + k for k in range(7)])
    frac = area_fraction(x, z, np.full(8, 0.01), (-0.02, 0.02, -0.02, 0.02))
    assert frac == pytest.approx(np.pi * 0.01**2 / 0.04**2, rel=0.02)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="more than 6"):
        hexatic_order([0, 1], [0, 1])
    x, z = triangular_lattice()
    with pytest.raises(ValueError, match="window_m"):
        area_fraction(x, z, np.full(x.size, 0.001), (1, 0, 0, 1))
