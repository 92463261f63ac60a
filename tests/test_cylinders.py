"""The cylinders model run by the real LIGGGHTS: multisphere bodies between the plates, one dump row per grain."""
from __future__ import annotations

import re

import numpy as np
import pytest

from analysis.io.dumps import iter_frames as read_frames
from liggghts_driver.derived import TYPE_TURNED, cylinder_layout, derive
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


def test_the_bodies_stay_upright(cylinder_run):
    # the polydisperse pile, 3 spheres per rim: with its tilts free, the sphere model rolled through
    # the gap between the rim spheres (12 of 174 upright 5 mm grains beyond 10 degrees in a pile
    # at 42 degree friction, one to 88); a real 5 x 5 mm cylinder has 2.9 degrees
    scene, d, run, m = cylinder_run
    lay = cylinder_layout(scene)
    frames = _bodies(run, d, scene)
    assert len(frames) == 2
    for _, xyz, radius in frames:
        assert np.abs(_axes(xyz, lay)[:, 1]).min() > np.cos(np.radians(1))
        assert (np.abs(xyz[..., 1]) + radius).max() < d.plate_y_m + 0.01 * scene.grains.diameter_m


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


# Equal grains (no polydispersity), the paper's D = L: upright cylinders alone order hexagonally.
EQUAL = {"model.kind": "cylinders", "grains.polydispersity": 0.0, "bulldozer.cycles": 1}
TURNED_FRACTION = 0.3


@pytest.fixture(scope="module")
def turned_runs(tmp_path_factory):
    """The tiny pile of equal cylinders, one cycle, without and with turned grains, on one seed;
    both with 4 spheres per rim, so that they differ only by the turned grains."""
    from tests.conftest import TINY

    runs = {}
    for fraction in (0.0, TURNED_FRACTION):
        over = {**EQUAL, "model.end_spheres": 4, "grains.turned_fraction": fraction}
        scene = scene_from_dict(apply_overrides(TINY, over))
        run = tmp_path_factory.mktemp(f"turned-{fraction}") / "run"
        runs[fraction] = scene, derive(scene), run, run_scene(scene, run, progress=False, after=after_run)
    return runs


def _bodies(run, d, scene):
    """Per frame of bodies.dump: each body's type, its spheres' positions (bodies x spheres x 3, m)
    and radii; a body's spheres have consecutive ids, the central one first."""
    n = d.spheres_per_grain
    out = []
    for f in read_frames(run / "bodies.dump"):
        ids = f.columns["id"]
        assert len(ids) % n == 0
        xyz = np.column_stack([f.columns[c] for c in ("x", "y", "z")]).reshape(-1, n, 3)
        types = f.columns["type"].reshape(-1, n)
        assert np.all(types == types[:, :1]) and np.all(np.diff(ids.reshape(-1, n), axis=1) == 1)
        out.append((types[:, 0], xyz, f.columns["radius"].reshape(-1, n)))
    return out


def _axes(xyz, lay):
    """Unit vector of each body's axis: from the centre of one rim to the other's."""
    k, end = lay["n_core"], lay["end_spheres"]
    a = xyz[:, k:k + end].mean(axis=1) - xyz[:, k + end:].mean(axis=1)
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_turned_runs_are_done_and_analysed_and_record_their_turned_grains(turned_runs):
    for fraction, (scene, d, run, m) in turned_runs.items():
        assert m["status"] == "done" and "metrics" in m and m["metrics"]["n_grains"] == m["grains"]
        assert not any("rayleigh" in w.lower() for w in m["warnings"]), m["warnings"]
        assert m["derived"]["turned_count"] == round(fraction * d.fill_count)
        f0 = next(iter(read_frames(run / "strobe.dump")))
        turned = int(np.sum(f0.columns["type"] == TYPE_TURNED))
        if fraction:
            assert m["turned_grains"] == turned == int(_markers(run)["settled"]["turned"])
        else:
            assert "turned_grains" not in m and turned == 0


def test_both_orientations_are_present_in_about_the_asked_fraction(turned_runs):
    scene, d, run, m = turned_runs[TURNED_FRACTION]
    assert d.turned_count == round(TURNED_FRACTION * d.fill_count)
    markers = _markers(run)
    assert abs(int(markers["filled"]["turned"]) - d.turned_count) <= 1  # insert/pack follows the distribution
    for f in read_frames(run / "strobe.dump"):
        share = np.mean(f.columns["type"] == TYPE_TURNED)
        assert abs(share - TURNED_FRACTION) < 0.06, share  # the trim removes bodies of both kinds at random


def test_turned_bodies_lie_along_x_and_upright_ones_along_y(turned_runs):
    scene, d, run, m = turned_runs[TURNED_FRACTION]
    lay = cylinder_layout(scene)
    frames = _bodies(run, d, scene)
    assert len(frames) == 2  # the start and the end of the cycles
    for types, xyz, _ in frames:
        axis = _axes(xyz, lay)
        turned = types == TYPE_TURNED
        assert turned.sum() == m["turned_grains"]
        # both turn about y only: turned ones stay in the x-z plane (measured: exactly, and at all
        # angles within it), upright ones across the layer (their tilts reached 8 deg when free)
        assert np.abs(axis[turned, 1]).max() < np.sin(np.radians(1))
        assert np.abs(axis[~turned, 1]).min() > np.cos(np.radians(1))


def test_both_kinds_stay_between_the_plates(turned_runs):
    scene, d, run, m = turned_runs[TURNED_FRACTION]
    for types, xyz, radius in _bodies(run, d, scene):
        reach = np.abs(xyz[..., 1]) + radius  # every sphere of every body
        assert reach.max() < d.plate_y_m + 0.01 * scene.grains.diameter_m
    for f in read_frames(run / "strobe.dump"):
        assert f.columns["x"].min() > -0.1 * scene.grains.diameter_m
        assert f.columns["x"].max() < scene.geometry.length_m


def test_turned_grains_lower_the_hexatic_order(turned_runs):
    psi6 = {f: m["metrics"]["psi6_mean"] for f, (_, _, _, m) in turned_runs.items()}
    psi6_initial = {f: m["metrics"]["psi6_mean_initial"] for f, (_, _, _, m) in turned_runs.items()}
    # measured (seed 3, 1 cycle, 167 and 159 grains): psi6_mean 0.600 without turned grains and
    # 0.548 with 0.3, psi6_mean_initial (settled, before the cycles) 0.599 and 0.515 (with the
    # upright grains' tilts free, before they turned about y only: 0.722 and 0.547, 0.676 and 0.556)
    assert psi6[TURNED_FRACTION] < psi6[0.0] - 0.04, psi6
    assert psi6_initial[TURNED_FRACTION] < psi6_initial[0.0] - 0.06, psi6_initial


def test_a_turned_run_extended_from_its_checkpoint_keeps_its_turned_grains_in_the_plane(turned_runs, tmp_path):
    import dataclasses
    import shutil

    scene, d, run, m = turned_runs[TURNED_FRACTION]
    longer = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, cycles=2))
    folder = tmp_path / "run"
    shutil.copytree(run, folder)
    m2 = run_scene(longer, folder, progress=False, after=after_run)
    assert m2["status"] == "done" and m2["extended_from_cycle"] == 1
    assert m2["turned_grains"] == m["turned_grains"] and m2["grains"] == m["grains"]
    frames = _bodies(folder, derive(longer), longer)
    assert len(frames) == 3  # the start, the end of the first run, the end of the extension
    types, xyz, _ = frames[-1]
    axis = _axes(xyz, cylinder_layout(longer))
    assert np.abs(axis[types == TYPE_TURNED, 1]).max() < np.sin(np.radians(1))  # the restart kept tflag
    assert np.abs(axis[types != TYPE_TURNED, 1]).min() > np.cos(np.radians(1))


def test_a_checkpoint_whose_bodies_could_tilt_is_not_extended(turned_runs, tmp_path):
    """A folder whose deck left the bodies free to tilt (as before every body turned about y only)
    is refused, with its files kept, rather than extended with grains that tumble."""
    import dataclasses
    import shutil

    from liggghts_driver.errors import InvalidInput

    scene, _, run, _ = turned_runs[0.0]
    folder = tmp_path / "run"
    shutil.copytree(run, folder)
    deck = folder / "in.deck"
    deck.write_text(deck.read_text().replace(" tflag off on off", ""))
    before = sorted(p.name for p in folder.iterdir())
    longer = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, cycles=2))
    with pytest.raises(InvalidInput, match=r"tflag off on off.*--force"):
        run_scene(longer, folder, progress=False, after=after_run)
    assert sorted(p.name for p in folder.iterdir()) == before
    assert read_manifest(folder)["status"] == "done"
