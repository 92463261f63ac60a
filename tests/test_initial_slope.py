"""A sloped initial surface through h0 at the wall or at the middle of the pile: the second holds
the flat pile's grains, so that starts can be compared at equal mass."""
from __future__ import annotations

import math

import pytest

from liggghts_driver.deck import render_deck
from liggghts_driver.derived import derive
from liggghts_driver.errors import SceneError
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import scene_from_dict

SLOPE = 15.0


def _scene(tiny_dict, slope=0.0, pivot="wall"):
    tiny_dict["geometry"].update(initial_slope_deg=slope, initial_slope_pivot=pivot)
    return scene_from_dict(tiny_dict)


def test_the_middle_pivot_keeps_the_flat_piles_area_and_lowers_the_surface_at_the_wall(tiny_dict):
    flat, wall, middle = (derive(_scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), s, p))
                          for s, p in ((0.0, "wall"), (SLOPE, "wall"), (SLOPE, "middle")))
    h0, length = tiny_dict["geometry"]["height_m"], tiny_dict["geometry"]["length_m"]
    assert middle.initial_surface_wall_m == pytest.approx(h0 - length / 2 * math.tan(math.radians(SLOPE)))
    assert wall.initial_surface_wall_m == flat.initial_surface_wall_m == h0
    assert abs(middle.n_grains_estimate - flat.n_grains_estimate) <= 1
    assert wall.n_grains_estimate > 1.25 * flat.n_grains_estimate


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
    grains = {}
    for slope, pivot in ((0.0, "wall"), (SLOPE, "middle"), (SLOPE, "wall")):
        scene = _scene(dict(tiny_dict, geometry=dict(tiny_dict["geometry"])), slope, pivot)
        m = run_scene(scene, tmp_path / f"{slope:g}-{pivot}", progress=False)
        assert m["status"] == "done"
        grains[slope, pivot] = m["grains"]
    flat = grains[0.0, "wall"]
    # seen on seeds 3, 4, 5: flat 154, 153, 157; about the middle 157, 155, 157; about the wall 211, 210, 211
    assert abs(grains[SLOPE, "middle"] - flat) <= 0.08 * flat
    assert grains[SLOPE, "wall"] > 1.2 * flat
