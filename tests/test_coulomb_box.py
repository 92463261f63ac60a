"""Where the Coulomb wedge meets the free surface, and whether the box holds the cyclic wedge."""
from __future__ import annotations

import numpy as np
import pytest

from analysis.physics.coulomb import InputError, box_holds_cyclic_wedge, cyclic_solution, wedge_reach


@pytest.mark.parametrize("alpha, beta, h0", [(45.0, 0.0, 0.06), (30.0, 12.0, 0.05), (20.0, -5.0, 0.1)])
def test_reach_lies_on_both_the_plane_and_the_surface(alpha, beta, h0):
    x = wedge_reach(alpha, beta, h0)
    assert x > 0
    assert x * np.tan(np.radians(alpha)) == pytest.approx(h0 + x * np.tan(np.radians(beta)))


def test_flat_surface_reach_is_h0_over_tan_alpha():
    np.testing.assert_allclose(wedge_reach([45.0, 22.0], 0.0, 0.06), [0.06, 0.06 / np.tan(np.radians(22))])


def test_reach_needs_a_plane_steeper_than_the_surface():
    with pytest.raises(InputError, match="alpha_deg"):
        wedge_reach(10.0, 15.0, 0.06)
    with pytest.raises(InputError, match="h0_m"):
        wedge_reach(30.0, 0.0, -1.0)


def test_box_check_flips_at_the_length_needed():
    phi, phi_w, h0, stroke = 24.0, 10.0, 0.06, 0.01
    sol = cyclic_solution(phi, phi_w)
    need = stroke + wedge_reach(sol.alpha_deg, sol.beta_deg, h0)
    short = box_holds_cyclic_wedge(0.99 * need, h0, phi, phi_w, stroke_m=stroke)
    long = box_holds_cyclic_wedge(1.01 * need, h0, phi, phi_w, stroke_m=stroke)
    assert short.holds is False and long.holds is True
    assert short.length_needed_m == pytest.approx(need) and short.beta_deg == pytest.approx(sol.beta_deg)


def test_a_stronger_packing_needs_a_longer_box():
    # beta_cyclic approaches phi faster than alpha_cyclic rises: the wedge lengthens without bound
    need = [box_holds_cyclic_wedge(0.15, 0.06, phi, 10.0).length_needed_m for phi in (16.0, 24.0, 32.0, 38.0)]
    assert np.all(np.diff(need) > 0) and need[-1] > 4 * need[0]


def test_box_check_without_cyclic_solution_says_why():
    check = box_holds_cyclic_wedge(1.0, 0.06, 40.0, 15.0)
    assert check.holds is None and check.length_needed_m is None and "2 phi + phi_w" in check.reason
