"""Calibration: the inversion of Coulomb's wedge, and a real measurement of a packing's angles."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.physics.calibration import angles_from_forces, first_cycle_forces, phi_from_ratio, pile_bulk
from analysis.physics.coulomb import active_limit, passive_limit


@pytest.mark.parametrize("phi,phi_w", [(20.0, 0.0), (24.0, 10.0), (35.0, 20.0)])
def test_phi_from_the_force_ratio_inverts_the_wedge(phi, phi_w):
    ratio = passive_limit(phi, phi_w)[1] / active_limit(phi, phi_w)[1]
    assert phi_from_ratio(ratio, phi_w) == pytest.approx(phi, abs=1e-6)


def test_both_angles_come_back_from_both_forces():
    P_p, P_a = passive_limit(28.0, 12.0)[1], active_limit(28.0, 12.0)[1]
    phi, phi_w = angles_from_forces(P_p, P_a)
    assert phi == pytest.approx(28.0, abs=1e-4) and phi_w == pytest.approx(12.0, abs=1e-4)


def test_an_impossible_ratio_is_an_error_not_an_angle():
    with pytest.raises(ValueError, match="below the wedge"):
        phi_from_ratio(0.5, 10.0)


def test_first_cycle_forces_take_the_tail_of_each_half():
    step = np.arange(0, 201)
    P = np.where(step <= 100, 1.0 + step / 100, 0.2)
    P[95] = 50.0  # one slip spike: the median ignores it
    push, pull = first_cycle_forces(pd.DataFrame({"step": step, "P_N": P}), 100)
    assert push == pytest.approx(1.855, abs=0.01) and pull == pytest.approx(0.2)


def test_pile_bulk_of_a_square_lattice():
    D = 0.005
    ix, iz = np.meshgrid(np.arange(20), np.arange(8), indexing="ij")
    pos = np.stack([(ix.ravel() + 0.5) * D, np.zeros(ix.size), (iz.ravel() + 0.5) * D], axis=1)
    h0, rho_b = pile_bulk(pos, np.full(ix.size, D / 2), 1000.0, D, D)
    assert h0 == pytest.approx(8 * D)
    assert rho_b == pytest.approx(1000.0 * np.pi / 4, rel=1e-9)  # square packing of disks


@pytest.mark.liggghts
def test_contact_friction_half_gives_a_macroscopic_phi_near_24_degrees(tiny_dict, tmp_path):
    from liggghts_driver.flows.calibrate import measure_angles
    from liggghts_driver.scene import apply_overrides, scene_from_dict

    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008}))
    m = measure_angles(scene, tmp_path, seeds=3)
    # measured: 23.9 +/- 1.3 deg (3 seeds); plain spheres with contact friction 0.5 stay far below 30
    assert 15 < m["phi_from_ratio_deg"] < 30
    assert m["phi_from_ratio_deg_err"] < 5
    assert len(m["runs"]) == 3 and all(r["P_passive_N"] > r["P_active_N"] > 0 for r in m["runs"])
