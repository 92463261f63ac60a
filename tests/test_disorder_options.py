"""Scene options that break the lattice's order: a size mixture, a random fill, a rough floor."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist, squareform

from liggghts_driver import deck
from liggghts_driver.derived import TYPE_BULLDOZER, TYPE_FLOOR, TYPE_GRAIN, cylinder_layout, derive
from liggghts_driver.errors import SceneError
from liggghts_driver.scene import apply_overrides, scene_from_dict

MIX = {"grains.small_fraction": 0.4, "grains.small_diameter_ratio": 0.6}


def atoms(text):
    rows = np.array([line.split() for line in text.split("Atoms\n\n")[1].splitlines()], dtype=float)
    return {"type": rows[:, 1].astype(int), "d": rows[:, 2], "x": rows[:, 4], "y": rows[:, 5], "z": rows[:, 6]}


def min_gap(a):
    gap = squareform(pdist(np.column_stack([a["x"], a["z"]]))) - (a["d"][:, None] + a["d"][None, :]) / 2
    np.fill_diagonal(gap, np.inf)
    return gap.min()


@pytest.mark.parametrize("overrides, key, rule", [
    ({"grains.small_fraction": 0.3}, "[grains] small_diameter_ratio", "must be < 1 when small_fraction > 0"),
    ({"grains.small_diameter_ratio": 0.6}, "[grains] small_fraction", "must be > 0 when small_diameter_ratio < 1"),
    ({"grains.small_fraction": 1.0}, "[grains] small_fraction", "[0, 1)"),
    ({"grains.small_diameter_ratio": 0.2}, "[grains] small_diameter_ratio", "[0.3, 1]"),
    ({**MIX, "grains.small_diameter_ratio": 0.5, "model.kind": "plates"}, "[grains] small_diameter_ratio",
     "below twice the smallest grain"),
    ({"grains.fill": "hexagonal"}, "[grains] fill", "must be one of lattice, random"),
    ({"grains.fill": "lattice", "model.kind": "cylinders"}, "[grains] fill", "always inserted at random"),
    ({"geometry.rough_floor": 1}, "[geometry] rough_floor", "must be true or false"),
    ({"geometry.rough_floor": True, "model.kind": "cylinders"}, "[geometry] rough_floor", "inplane or plates only"),
    ({"bulldozer.rough_face": True, "model.kind": "cylinders"}, "[bulldozer] rough_face", "inplane or plates only"),
    ({"bulldozer.rough_face": "yes"}, "[bulldozer] rough_face", "must be true or false"),
])
def test_invalid_disorder_options_name_key_value_and_rule(tiny_dict, overrides, key, rule):
    with pytest.raises(SceneError) as e:
        scene_from_dict(apply_overrides(tiny_dict, overrides))
    assert any(k == key and rule in r for k, _, r in e.value.problems), e.value.problems


def test_mixture_has_the_asked_number_of_small_grains_and_a_shorter_timestep(tiny_dict):
    one = derive(scene_from_dict(tiny_dict))
    scene = scene_from_dict(apply_overrides(tiny_dict, MIX))
    d = derive(scene)
    a = atoms(deck.fill_data(scene, d))
    small = a["d"] < 0.6 * 0.005 * 1.1 + 1e-12
    assert small.sum() == d.small_count == round(0.4 * d.fill_count)
    assert a["d"][small].min() >= d.diameter_min_m - 1e-12 and a["d"][~small].min() >= 0.005 * 0.9 - 1e-12
    assert d.diameter_min_m == pytest.approx(0.6 * one.diameter_min_m)
    assert d.timestep_s < one.timestep_s  # the small grains set the Rayleigh time
    # the same area of grains as one size: more of them
    assert d.fill_count > one.fill_count
    assert np.sum(a["d"] ** 2) == pytest.approx(one.fill_count * 0.005**2, rel=0.1)


def test_random_fill_is_reproducible_without_overlaps_and_off_the_lattice(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {**MIX, "grains.fill": "random"}))
    d = derive(scene)
    text = deck.fill_data(scene, d)
    assert text == deck.fill_data(scene, d)
    a = atoms(text)
    assert len(a["x"]) == d.fill_count and min_gap(a) >= 0
    assert (a["x"] - a["d"] / 2).min() >= 0 and (a["x"] + a["d"] / 2).max() <= scene.geometry.length_m
    assert (a["z"] - a["d"] / 2).min() >= 0 and (a["z"] + a["d"] / 2).max() <= d.fill_top_m < d.box_z_m[1]
    s = d.lattice_spacing_m
    on_lattice = np.abs((a["z"] / s - 0.5) - np.round(a["z"] / s - 0.5)) < 0.01
    assert on_lattice.mean() < 0.1
    lattice = atoms(deck.fill_data(scene_from_dict(apply_overrides(tiny_dict, MIX))))
    assert np.all(np.abs((lattice["z"] / s - 0.5) - np.round(lattice["z"] / s - 0.5)) < 1e-6)


def test_rough_floor_is_a_row_of_floor_type_from_under_the_wall_to_the_far_wall(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"geometry.rough_floor": True, "grains.fill": "random"}))
    d = derive(scene)
    a = atoms(deck.fill_data(scene, d))
    floor = a["type"] == TYPE_FLOOR
    D = scene.grains.diameter_m
    assert floor.sum() == d.rough_floor_count > 10 and (a["type"] == TYPE_GRAIN).sum() == d.fill_count
    np.testing.assert_allclose(a["z"][floor], D / 2)
    np.testing.assert_allclose(a["d"][floor], D)
    gaps = np.diff(np.sort(a["x"][floor]))
    assert np.all(gaps <= D + 1e-12) and np.all(gaps > 0.9 * D)
    assert a["x"][floor].min() < 0  # no smooth strip in front of the wall...
    assert a["x"][floor].max() + D / 2 == pytest.approx(scene.geometry.length_m)  # ...nor at the far wall
    assert min_gap(a) >= -1e-12  # the grains start above the row
    stl_z = [float(line.split()[3]) for line in deck.wall_stl(scene, d).splitlines() if "vertex" in line]
    assert min(stl_z) == d.wall_bottom_m > D  # the wall passes over the row
    text = deck.render_deck(scene, d)
    assert f"group           roughfloor type {TYPE_FLOOR}" in text
    assert "fix integrate   grains nve/sphere" in text and "dump floor      roughfloor" in text


def test_options_left_out_render_the_same_deck_as_before(tiny_dict):
    plain = scene_from_dict(tiny_dict)
    explicit = scene_from_dict(apply_overrides(tiny_dict, {"grains.fill": "lattice", "grains.small_fraction": 0.0,
                                                           "geometry.rough_floor": False}))
    assert deck.render_deck(plain) == deck.render_deck(explicit) and "roughfloor" not in deck.render_deck(plain)
    assert deck.fill_data(plain) == deck.fill_data(explicit)


def test_cylinder_mixture_inserts_the_asked_number_fraction(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {**MIX, "model.kind": "cylinders", "model.plate_gap": 1.1}))
    sizes = deck.cylinders_context(scene, derive(scene))["sizes"]
    small = [s for s in sizes if s["diameter_m"] < 0.005 * 0.6 * 1.1 + 1e-12]
    assert len(small) == len(sizes) // 2
    # LIGGGHTS' mass fractions divided by each class's mass give the number fractions back
    numbers = np.array([s["mass_fraction"] / s["mass_kg"] for s in sizes])
    numbers /= numbers.sum()
    assert numbers[[sizes.index(s) for s in small]].sum() == pytest.approx(0.4)
    assert len(cylinder_layout(scene)["sizes"]) == len(sizes)


def first_face_contact_z(a, face, z, r):
    """Centre height of the face grain a loose grain of radius r at height z meets first as the
    face advances toward it along x (the face's contacts are level with its path)."""
    fx, fz, fr = a["x"][face], a["z"][face], a["d"][face] / 2
    reach = (fr + r) ** 2 - (z - fz) ** 2
    touch = np.where(reach > 0, fx + np.sqrt(np.clip(reach, 0, None)), -np.inf)
    return fz[np.argmax(touch)]


def test_rough_face_is_a_column_in_front_of_the_mesh_on_a_grain_no_loose_grain_gets_under(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.rough_face": True, **MIX}))
    d = derive(scene)
    a = atoms(deck.fill_data(scene, d))
    face = a["type"] == TYPE_BULLDOZER
    D = scene.grains.diameter_m
    assert face.sum() == d.rough_face_count and (a["z"][face].max() + D / 2) <= d.wall_height_m
    np.testing.assert_allclose(a["x"][face] + a["d"][face] / 2, 0.0, atol=1e-12)  # fronts at the face
    lowest = np.argmin(np.where(face, a["z"], np.inf))
    assert a["d"][lowest] == pytest.approx(d.diameter_min_m)
    assert a["z"][lowest] == pytest.approx(d.diameter_min_m / 2)  # on the floor
    column = np.sort(a["z"][face])[1:]
    np.testing.assert_allclose(np.diff(column), D)
    assert min_gap(a) >= -1e-10  # touching, to the data file's 10 digits
    # any loose grain on the floor meets the face at or above the centre of the grain it touches:
    # pushed level or up, never pressed into the floor
    for diameter in np.linspace(d.diameter_min_m, d.diameter_max_m, 25):
        assert first_face_contact_z(a, face, diameter / 2, diameter / 2) <= diameter / 2 + 1e-12
    stl_x = {float(line.split()[1]) for line in deck.wall_stl(scene, d).splitlines() if "vertex" in line}
    assert stl_x == {d.wall_mesh_x_m} and d.wall_mesh_x_m < -D  # behind the face's grains, not touching them
    text = deck.render_deck(scene, d)
    assert "fix facemove    face move variable v_facedx" in text and "delete_atoms    group cut" in text
    assert "variable        P equal -f_bulldozer[1]-c_facefx" in text
    assert "mass(face)*9.80665)" in text and "9.81" not in text


def test_rough_face_over_a_rough_floor_pushes_the_grains_in_its_dips_level_or_up(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.rough_face": True, "geometry.rough_floor": True,
                                                        **MIX}))
    d = derive(scene)
    a = atoms(deck.fill_data(scene, d))
    D = scene.grains.diameter_m
    face, floor = a["type"] == TYPE_BULLDOZER, a["type"] == TYPE_FLOOR
    spacing = np.diff(np.sort(a["x"][floor]))[0]
    lowest = np.argmin(np.where(face, a["z"], np.inf))
    # the lowest face grain's centre is where a smallest loose grain sits in a dip of the row
    dip = D / 2 + np.sqrt(((D + d.diameter_min_m) / 2) ** 2 - (spacing / 2) ** 2)
    assert a["z"][lowest] == pytest.approx(dip) and a["d"][lowest] == pytest.approx(d.diameter_min_m)
    for diameter in np.linspace(d.diameter_min_m, d.diameter_max_m, 25):
        z = D / 2 + np.sqrt(((D + diameter) / 2) ** 2 - (spacing / 2) ** 2)
        assert first_face_contact_z(a, face, z, diameter / 2) <= z + 1e-12
    # over the whole stroke the rest of the face clears the row, the mesh stays above it; the
    # lowest grain passes through the row, whose pairs with the face are excluded
    others = face & (np.arange(len(face)) != lowest)
    assert d.wall_bottom_m > D
    for shift in np.linspace(0, scene.bulldozer.amplitude_m, 11):
        dist = np.hypot(a["x"][others][:, None] + shift - a["x"][floor][None, :],
                        a["z"][others][:, None] - a["z"][floor][None, :])
        assert dist.min() > D
    assert f"neigh_modify    exclude type {TYPE_BULLDOZER} {TYPE_FLOOR}" in deck.render_deck(scene, d)
