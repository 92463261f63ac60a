"""The disorder options run in the real LIGGGHTS and keep their promises on tiny scenes."""
from __future__ import annotations

import numpy as np
import pytest

from analysis.io.dumps import iter_frames
from analysis.physics.packing import psi6_mean
from liggghts_driver.derived import derive
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import apply_overrides, scene_from_dict

pytestmark = pytest.mark.liggghts

MIX = {"grains.small_fraction": 0.5, "grains.small_diameter_ratio": 0.6}


def run(tiny_dict, tmp_path, overrides):
    scene = scene_from_dict(apply_overrides(tiny_dict, overrides))
    m = run_scene(scene, tmp_path / "run", progress=False)
    assert m["status"] == "done"
    return scene, derive(scene), list(iter_frames(tmp_path / "run" / "strobe.dump"))


def test_mixture_pile_holds_grains_of_both_sizes(tiny_dict, tmp_path):
    scene, d, frames = run(tiny_dict, tmp_path, MIX)
    D, p = scene.grains.diameter_m, scene.grains.polydispersity
    for f in (frames[0], frames[-1]):
        diameter = 2 * f.columns["radius"]
        small = diameter <= 0.6 * D * (1 + p) + 1e-9
        assert np.all(diameter[~small] >= D * (1 - p) - 1e-9)
        assert 0.3 < small.mean() < 0.7  # trimming to h0 keeps both sizes in about the asked fraction


def test_random_mixture_pile_is_disordered_after_a_cycle(tiny_dict, tmp_path):
    _, _, frames = run(tiny_dict, tmp_path / "mix", {**MIX, "grains.fill": "random"})
    _, _, single = run(tiny_dict, tmp_path / "single", {})
    mix, one = (psi6_mean(f[-1].columns["x"], f[-1].columns["z"]) for f in (frames, single))
    # a pile this small is half edge, which lowers |psi6| of any packing: compare with one size too
    assert mix < 0.5 and mix < one - 0.03


def test_rough_floor_row_stays_fixed_under_the_grains(tiny_dict, tmp_path):
    scene, d, frames = run(tiny_dict, tmp_path, {"geometry.rough_floor": True})
    floor = list(iter_frames(tmp_path / "run" / "floor.dump"))
    assert [f.step for f in floor] == [0, d.cycle_steps]
    first, last = floor[0].columns, floor[-1].columns
    assert len(first["id"]) == d.rough_floor_count
    for c in ("x", "y", "z"):
        np.testing.assert_array_equal(last[c], first[c])
    np.testing.assert_allclose(first["z"], scene.grains.diameter_m / 2)
    g = frames[-1].columns
    # the grains rest on the row, not on the flat floor beneath
    assert (g["z"] - g["radius"]).min() > 0.2 * scene.grains.diameter_m


def test_cylinder_mixture_pile_holds_cylinders_of_both_sizes(tiny_dict, tmp_path):
    scene, d, frames = run(tiny_dict, tmp_path, {**MIX, "model.kind": "cylinders"})
    core = 2 * frames[-1].columns["radius"]  # the central sphere: min(d, L) = d for these cylinders
    small = core <= 0.6 * scene.grains.diameter_m * (1 + scene.grains.polydispersity) + 1e-9
    assert 0.3 < small.mean() < 0.7


def pull_friction(run_dir, n_half):
    """Median |Fz / P| over the tail of every pull: the wall friction the pile mobilises."""
    w = np.loadtxt(run_dir / "wall_force.txt", comments="#")
    phase = w[:, 0] % (2 * n_half)
    tail = phase > 1.7 * n_half
    return float(np.median(np.abs(w[tail, 4] / w[tail, 3])))


def test_rough_face_moves_with_the_wall_and_grips_the_pile(tiny_dict, tmp_path):
    over = {"bulldozer.cycles": 2}
    scene, d, _ = run(tiny_dict, tmp_path / "rough", {**over, "bulldozer.rough_face": True})
    face = list(iter_frames(tmp_path / "rough" / "run" / "face.dump"))
    assert [f.step for f in face] == [k * d.steps_per_half_cycle for k in range(5)]
    A = scene.bulldozer.amplitude_m
    for k, f in enumerate(face):
        assert len(f.columns["id"]) == d.rough_face_count
        np.testing.assert_allclose(f.columns["x"] + f.columns["radius"], A if k % 2 else 0.0, atol=1e-9)
        np.testing.assert_allclose(f.columns["z"], face[0].columns["z"])
    _, smooth_d, _ = run(tiny_dict, tmp_path / "smooth", over)
    rough = pull_friction(tmp_path / "rough" / "run", d.steps_per_half_cycle)
    smooth = pull_friction(tmp_path / "smooth" / "run", smooth_d.steps_per_half_cycle)
    # 1.7 on this seed (2.9 before the face's lowest grain was lowered: part of that grip was the
    # face pressing grains into the floor)
    assert rough > 1.5 * smooth


def test_rough_face_at_high_friction_pinches_no_small_grain_against_the_floor(tiny_dict, tmp_path):
    # the setting that jammed every seed of the calibration (docs/calibration.md, "pinched"):
    # contact and face friction 42 deg, rolling 0.3, the 3/5 mm-like mixture, a stiff material
    over = {**MIX, "grains.fill": "random", "bulldozer.rough_face": True, "material.friction_deg": 42.0,
            "material.wall_friction_deg": 42.0, "material.rolling_friction": 0.3,
            "material.youngs_modulus_pa": 5e7, "bulldozer.cycles": 2, "bulldozer.amplitude_m": 0.01,
            "bulldozer.period_s": 1.0}
    m = run_scene(scene_from_dict(apply_overrides(tiny_dict, over)), tmp_path / "run", progress=False)
    assert m["status"] == "done"
    assert m["max_overlap_rel"] < 0.02


def test_analysis_reports_the_last_frames_psi6_mean(tiny_dict, tmp_path):
    from analysis.compute import analyze
    from liggghts_driver.flows.postprocess import run_file

    _, _, frames = run(tiny_dict, tmp_path, {**MIX, "bulldozer.cycles": 2})
    metrics = analyze(run_file(tmp_path / "run"))
    last = frames[-1].columns
    assert metrics["psi6_mean"] == pytest.approx(psi6_mean(last["x"], last["z"]), rel=1e-6)
