"""A sloped initial surface through h0 at the wall or holding the flat pile's grains (a plane
through the middle of the pile, or sloped over a stretch from the wall and flat beyond), so that
starts can be compared at equal mass."""
from __future__ import annotations

import math

import numpy as np
import pytest

from liggghts_driver.deck import render_deck
from liggghts_driver.derived import derive, initial_area
from liggghts_driver.errors import SceneError
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import scene_from_dict

SLOPE = 15.0
STEEP, STRETCH_M = 25.0, 0.04   # on the 0.1 m tiny pile a plane at 25 deg would leave 3 D at the wall


def _scene(tiny_dict, slope=0.0, pivot="wall", stretch_m=None):
    tiny_dict["geometry"].update(initial_slope_deg=slope, initial_slope_pivot=pivot)
    if stretch_m is not None:
        tiny_dict["geometry"]["initial_slope_length_m"] = stretch_m
    return scene_from_dict(tiny_dict)


def test_the_middle_pivot_keeps_the_flat_piles_area_and_lowers_the_surface_at_the_wall(tiny_dict):
    flat, wall, middle = (derive(_scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), s, p))
                          for s, p in ((0.0, "wall"), (SLOPE, "wall"), (SLOPE, "middle")))
    h0, length = tiny_dict["geometry"]["height_m"], tiny_dict["geometry"]["length_m"]
    assert middle.initial_surface_wall_m == pytest.approx(h0 - length / 2 * math.tan(math.radians(SLOPE)))
    assert wall.initial_surface_wall_m == flat.initial_surface_wall_m == h0
    assert abs(middle.n_grains_estimate - flat.n_grains_estimate) <= 1
    assert wall.n_grains_estimate > 1.25 * flat.n_grains_estimate


def test_a_start_sloped_over_a_stretch_holds_the_flat_piles_grains_where_a_plane_would_reach_the_floor(tiny_dict):
    h0, length = tiny_dict["geometry"]["height_m"], tiny_dict["geometry"]["length_m"]
    t = math.tan(math.radians(STEEP))
    flat = _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])))
    kinked = _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), STEEP, "middle", STRETCH_M)
    d = derive(kinked)
    # the area under z = h_wall + min(x, l) tan(beta) over [0, L]: h_wall L + t (l^2 / 2 + l (L - l)) = h0 L
    h_wall = h0 - t * STRETCH_M * (length - STRETCH_M / 2) / length
    assert d.initial_surface_wall_m == pytest.approx(h_wall)
    assert d.initial_surface_top_m == pytest.approx(h_wall + t * STRETCH_M)
    assert initial_area(kinked.geometry) == pytest.approx(h0 * length)
    assert abs(d.n_grains_estimate - derive(flat).n_grains_estimate) <= 1
    # sloped over the whole pile it is the plane through the middle
    whole = _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), SLOPE, "middle", length)
    assert derive(whole).initial_surface_top_m is None
    assert derive(whole).initial_surface_wall_m == pytest.approx(h0 - length / 2 * math.tan(math.radians(SLOPE)))
    with pytest.raises(SceneError, match=r"initial_slope_pivot = 'middle': puts the initial surface at .* at the wall"):
        _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), STEEP, "middle")
    # about the wall the stretch rises from h0 and stays level beyond it
    raised = _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), STEEP, "wall", STRETCH_M)
    assert initial_area(raised.geometry) == pytest.approx(h0 * length + t * STRETCH_M * (length - STRETCH_M / 2))


def test_a_sloped_stretch_longer_than_the_pile_or_without_a_slope_is_refused(tiny_dict):
    with pytest.raises(SceneError, match=r"initial_slope_length_m = 0.2: must be at most length_m = 0.1 m"):
        _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), SLOPE, "middle", 0.2)
    with pytest.raises(SceneError, match=r"initial_slope_length_m = 0.05: needs a sloped start"):
        _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), 0.0, "middle", 0.05)


def test_the_deck_trims_above_the_slope_or_above_the_level_beyond_it(tiny_dict):
    scene = _scene(tiny_dict, STEEP, "middle", STRETCH_M)
    d = derive(scene)
    lines = {ln.split()[1]: ln.split() for ln in render_deck(scene).splitlines() if ln.startswith("region ")}
    assert float(lines["above_slope"][5]) == pytest.approx(d.initial_surface_wall_m, rel=1e-9)
    assert float(lines["above_flat"][7]) == pytest.approx(d.initial_surface_top_m, rel=1e-9)
    assert lines["above"][2:] == ["union", "2", "above_slope", "above_flat"]


def test_the_deck_trims_along_the_plane_through_the_lowered_wall_height(tiny_dict):
    scene = _scene(tiny_dict, SLOPE, "middle")
    deck = render_deck(scene)
    line = next(ln for ln in deck.splitlines() if ln.startswith("region          above plane"))
    z = float(line.split()[5])
    assert z == pytest.approx(derive(scene).initial_surface_wall_m, rel=1e-9)


def test_a_pivot_that_sinks_the_surface_at_the_wall_is_refused(tiny_dict):
    tiny_dict["geometry"]["length_m"] = 0.2
    with pytest.raises(SceneError, match=r"initial_slope_pivot = 'middle': puts the initial surface at .* at the wall"):
        _scene(tiny_dict, 30.0, "middle")
    with pytest.raises(SceneError, match="initial_slope_pivot = 'centre': must be one of wall, middle"):
        _scene(tiny_dict, 10.0, "centre")


@pytest.mark.liggghts
def test_a_sloped_start_about_the_middle_holds_the_flat_piles_grains(tiny_dict, tmp_path):
    from analysis.io.dumps import iter_frames as read_frames
    from analysis.physics.surface import surface_profiles

    grains = {}
    starts = ((0.0, "wall", None), (SLOPE, "middle", None), (SLOPE, "wall", None), (STEEP, "middle", STRETCH_M))
    for slope, pivot, stretch in starts:
        scene = _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), slope, pivot, stretch)
        m = run_scene(scene, tmp_path / f"{slope:g}-{pivot}-{stretch}", progress=False)
        assert m["status"] == "done"
        grains[slope, pivot] = m["grains"]
    flat = grains[0.0, "wall"]
    # seen on seeds 3, 4, 5: flat 154, 153, 157; about the middle 157, 155, 157; about the wall 211, 210, 211
    assert abs(grains[SLOPE, "middle"] - flat) <= 0.08 * flat
    assert grains[SLOPE, "wall"] > 1.2 * flat
    assert abs(grains[STEEP, "middle"] - flat) <= 0.08 * flat
    # the kinked start's surface, settled after trimming: low at the wall, level beyond the stretch
    d, D = derive(scene), scene.grains.diameter_m
    f0 = next(iter(read_frames(tmp_path / f"{STEEP:g}-middle-{STRETCH_M}" / "strobe.dump")))
    edges = np.arange(0, scene.geometry.length_m + D, D)
    h = surface_profiles(f0.vectors("x", "y", "z"), f0.columns["radius"], edges)
    x = 0.5 * (edges[1:] + edges[:-1])
    assert abs(np.nanmean(h[x < 2 * D]) - d.initial_surface_wall_m) < 1.5 * D
    assert abs(np.nanmean(h[x > STRETCH_M + 2 * D]) - d.initial_surface_top_m) < D
