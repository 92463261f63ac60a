"""The cylinders model run by the real LIGGGHTS: multisphere bodies between the plates, one dump row per grain."""
from __future__ import annotations

import re

import numpy as np
import pytest

from analysis.io.dumps import iter_frames as read_frames
from liggghts_driver.derived import cylinder_layout, derive
from liggghts_driver.flows.postprocess import after_run
from liggghts_driver.runner import read_manifest, run_scene
from liggghts_driver.scene import apply_overrides, scene_from_dict

pytestmark = pytest.mark.liggghts


@pytest.fixture(scope="module")
def cylinder_run(tmp_path_factory):
    """The tiny pile (about 170 grains) as cylinders, 2 cycles, analysed as a study run is."""
    from tests.conftest import TINY

    scene = scene_from_dict(apply_overrides(TINY, {"model.kind": "cylinders", "bulldozer.cycles": 2}))
    run = tmp_path_factory.mktemp("cylinders") / "run"
    manifest = run_scene(scene, run, progress=False, after=after_run)
    return scene, derive(scene), run, manifest


def _markers(run):
    text = (run / "screen.txt").read_text(errors="replace")
    return {m.group(1): dict(kv.split("=") for kv in m.group(2).split())
            for m in re.finditer(r"^EMBANKMENT stage=(\w+)(.*)$", text, re.M)}


def test_the_run_is_done_and_analysed(cylinder_run):
    scene, d, run, m = cylinder_run
    assert m["status"] == "done" and read_manifest(run)["status"] == "done"
    assert "metrics" in m and m["metrics"]["n_grains"] == m["grains"]
    assert not any("rayleigh" in w.lower() for w in m["warnings"]), m["warnings"]
    assert not (run / "settled.data").exists()  # a data file would not keep the bodies


def test_the_dump_has_one_row_per_body_at_every_extreme(cylinder_run):
    scene, d, run, m = cylinder_run
    markers = _markers(run)
    n_bodies = int(markers["settled"]["grains"])
    assert int(markers["settled"]["spheres"]) == d.spheres_per_grain * n_bodies == 7 * n_bodies
    assert int(markers["done"]["spheres"]) == 7 * n_bodies
    assert 0.8 * d.n_grains_estimate < n_bodies < 1.25 * d.n_grains_estimate
    frames = list(read_frames(run / "strobe.dump"))
    assert [f.step for f in frames] == [k * d.steps_per_half_cycle for k in range(d.n_frames)]
    core_radii = {round(s["core_radius_m"], 9) for s in cylinder_layout(scene)["sizes"]}
    ids0 = frames[0].columns["id"]
    for f in frames:
        assert f.natoms == n_bodies == m["grains"]
        np.testing.assert_array_equal(f.columns["id"], ids0)
        assert set(np.round(f.columns["radius"], 9)) <= core_radii  # the central sphere of each body


def test_the_grains_stay_between_the_plates(cylinder_run):
    scene, d, run, m = cylinder_run
    L = d.thickness_m
    for f in read_frames(run / "strobe.dump"):
        reach = np.abs(f.columns["y"]) + L / 2  # the end face nearest a plate
        assert reach.max() < d.plate_y_m + 0.02 * L
        assert f.columns["x"].min() > -0.1 * scene.grains.diameter_m
        assert f.columns["x"].max() < scene.geometry.length_m


def test_the_wall_pushes_at_the_pushed_extreme(cylinder_run):
    scene, d, run, m = cylinder_run
    data = np.loadtxt(run / "wall_force.txt", comments="#")
    step, wall_x, P = data[:, 0].astype(int), data[:, 2], data[:, 3]
    extremes = step % d.steps_per_half_cycle == 0
    k = step[extremes] // d.steps_per_half_cycle
    np.testing.assert_allclose(wall_x[extremes], np.where(k % 2 == 1, scene.bulldozer.amplitude_m, 0.0), atol=1e-9)
    pushed, pulled = P[extremes][k % 2 == 1], P[extremes][k % 2 == 0]
    assert len(pushed) == 2 and np.all(pushed > 0) and np.all(pushed > pulled.max())


def test_the_pile_settles_to_about_h0(cylinder_run):
    scene, d, run, m = cylinder_run
    f0 = next(iter(read_frames(run / "strobe.dump")))
    x, z, r = f0.columns["x"], f0.columns["z"], f0.columns["radius"]
    D, h0 = scene.grains.diameter_m, scene.geometry.height_m
    top = z + r
    assert top.max() < h0 + D  # trimmed by body centre, then settled
    surface = [top[(x >= a) & (x < a + 2 * D)].max() for a in np.arange(D, scene.geometry.length_m - 3 * D, 2 * D)]
    assert abs(np.median(surface) - h0) < 1.5 * D
    assert z.min() > 0 and np.all(z - r > -0.05 * r)  # resting on the floor, not through it
