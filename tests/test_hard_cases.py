"""Numerical stability on hard cases, each with an explicit pass criterion (real LIGGGHTS runs)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.io.dumps import iter_frames
from liggghts_driver.derived import derive
from liggghts_driver.errors import SceneError
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import apply_overrides, scene_from_dict

pytestmark = pytest.mark.liggghts


def positions(run_dir):
    return np.stack([f.vectors("x", "z") for f in iter_frames(run_dir / "strobe.dump")])


def run(tiny_dict, tmp_path, overrides):
    scene = scene_from_dict(apply_overrides(tiny_dict, overrides))
    return scene, derive(scene), run_scene(scene, tmp_path / "run", progress=False)


def test_timestep_at_the_limit_runs_and_above_it_is_refused(tiny_dict, tmp_path):
    scene, d, m = run(tiny_dict, tmp_path, {"numerics.rayleigh_fraction": 0.3})
    assert m["status"] == "done" and 0.29 < d.rayleigh_fraction <= 0.3
    with pytest.raises(SceneError, match="Rayleigh time"):
        scene_from_dict(apply_overrides(tiny_dict, {"numerics.timestep_s": 1.05 * 0.3 * d.rayleigh_time_s}))


def test_soft_grains_warn_about_their_overlap_and_stiff_ones_do_not(tiny_dict, tmp_path):
    _, _, soft = run(tiny_dict, tmp_path / "soft", {"material.youngs_modulus_pa": 1e5})
    assert soft["max_overlap_rel"] > 0.01
    assert any("overlap" in w for w in soft["warnings"])
    _, _, stiff = run(tiny_dict, tmp_path / "stiff", {"material.youngs_modulus_pa": 2e8})
    assert stiff["max_overlap_rel"] < 0.002
    assert not any("overlap" in w for w in stiff["warnings"])
    # Hertz: overlap ~ E^(-2/3) at a given load
    ratio = soft["max_overlap_rel"] / stiff["max_overlap_rel"]
    assert 0.3 * 2000 ** (2 / 3) < ratio < 3 * 2000 ** (2 / 3)


def test_high_friction_where_the_theory_has_no_cyclic_solution_runs_cleanly(tiny_dict, tmp_path):
    from analysis.physics.coulomb import cyclic_solution

    assert cyclic_solution(40.0, 30.0).reason is not None
    _, d, m = run(tiny_dict, tmp_path, {"material.friction_deg": 40.0, "material.wall_friction_deg": 30.0,
                                        "bulldozer.cycles": 2})
    assert m["status"] == "done" and m["grains"] > 100
    assert m["max_overlap_rel"] < 0.03


@pytest.mark.parametrize("stroke", ["largest", "smallest"])
def test_largest_and_smallest_strokes(tiny_dict, tmp_path, stroke):
    h0 = tiny_dict["geometry"]["height_m"]
    D = tiny_dict["grains"]["diameter_m"]
    amplitude = 0.2 * h0 if stroke == "largest" else D / 2
    scene, d, m = run(tiny_dict, tmp_path, {"bulldozer.amplitude_m": amplitude, "bulldozer.cycles": 2})
    assert m["status"] == "done"
    xz = positions(tmp_path / "run")
    near_wall = xz[0, :, 0] < 2 * D
    push = xz[1, near_wall, 0] - xz[0, near_wall, 0]
    # grains at the wall follow its push by a good part of the stroke
    assert np.median(push) > 0.3 * amplitude


def thermo_rows(run_dir, stage="cycles"):
    """Thermo rows (step, atoms, ke, ...) printed during one stage of the deck (the cyclic stage
    runs on across its checkpoints)."""
    rows, inside = [], False
    for line in (run_dir / "screen.txt").read_text(errors="replace").splitlines():
        if line.startswith("EMBANKMENT stage="):
            inside = line.startswith(f"EMBANKMENT stage={stage} ") or (
                inside and line.startswith("EMBANKMENT stage=checkpoint "))
            continue
        parts = line.split()
        if inside and len(parts) == 7 and parts[0].isdigit():
            rows.append([float(p) for p in parts])
    return np.array(rows)


def test_a_long_run_keeps_its_grains_and_a_bounded_energy(tiny_dict, tmp_path):
    scene, d, m = run(tiny_dict, tmp_path, {"bulldozer.cycles": 12})
    frames = list(iter_frames(tmp_path / "run" / "strobe.dump"))
    assert len(frames) == 25 and all(f.natoms == m["grains"] for f in frames)
    rows = thermo_rows(tmp_path / "run")
    assert np.all(rows[:, 1] == m["grains"])
    b = scene.bulldozer
    v_wall = math.pi * b.amplitude_m / b.period_s
    # no grain sustains more than a few times the wall's top speed
    bound = m["grains"] * d.grain_mass_kg * (3 * v_wall) ** 2 / 2
    assert rows[:, 2].max() < bound
    cycle = rows[:, 0] // (2 * d.steps_per_half_cycle)
    first, last = rows[cycle < 4, 2].max(), rows[cycle >= 8, 2].max()
    assert last < 2 * first  # no growth of the kinetic energy over the cycles


def test_ratcheting_below_yield_is_measured_and_small(tiny_dict, tmp_path, record_property):
    """A stroke of 0.2% of a grain moves no grain plastically: what drift remains is the contact
    model's ratcheting (plus the creep of the settled pile), per cycle and in grain diameters."""
    D = tiny_dict["grains"]["diameter_m"]
    scene, d, m = run(tiny_dict, tmp_path, {"bulldozer.amplitude_m": 0.002 * D, "bulldozer.cycles": 6})
    xz = positions(tmp_path / "run")
    pulled = xz[::2]  # same phase, one frame per cycle
    drift = np.linalg.norm(np.diff(pulled, axis=0), axis=2).mean(axis=1) / D  # mean |step| per cycle
    record_property("ratchet_drift_D_per_cycle", drift.tolist())
    print("ratcheting drift per cycle (grain diameters):", " ".join(f"{x:.2e}" for x in drift))
    # the first cycles still carry the creep of a briefly settled pile; then the drift must fall
    # below 1e-4 D per cycle (measured here: about 1e-6 D)
    assert np.all(drift[4:] < 1e-4)
    assert drift[-1] < drift[0]
