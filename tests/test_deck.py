"""The rendered deck: strict templates, readable, every scene value where LIGGGHTS reads it."""
from __future__ import annotations

import jinja2
import numpy as np
import pytest

from liggghts_driver import deck
from liggghts_driver.derived import cylinder_layout, derive
from liggghts_driver.errors import InvalidInput
from liggghts_driver.scene import apply_overrides, scene_from_dict


def test_a_missing_template_variable_is_an_error_not_an_empty_string(tiny_dict):
    scene = scene_from_dict(tiny_dict)
    ctx = deck.context(scene)
    del ctx["motion"]
    with pytest.raises(jinja2.UndefinedError):
        deck._environment().get_template(deck.TEMPLATE).render(**ctx)


def test_deck_names_its_values_and_comments_its_stages(tiny_dict):
    scene = scene_from_dict(tiny_dict)
    d = derive(scene)
    text = deck.render_deck(scene)
    assert f"variable nhalf      equal {d.steps_per_half_cycle}" in text
    assert "# ---------------------------------------------------------------- cycles" in text
    assert "read_data       fill.data" in text
    assert "dump_modify     strobe sort id" in text
    assert "setforce NULL 0.0 NULL" in text and "yplane" not in text
    assert "rigid" not in text and "rolling_friction" not in text


def test_plates_lid_and_rolling_friction_change_the_deck(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"model.kind": "plates", "lid": {"mass_kg": 0.02},
                                                        "material.rolling_friction": 0.1}))
    text = deck.render_deck(scene)
    assert text.count("primitive type 4 yplane") == 2 and "setforce" not in text
    assert "fix lidbody     lid rigid single" in text and "neigh_modify    exclude type 5 5" in text
    assert "rolling_friction epsd2" in text and "coefficientRollingFriction" in text


def test_wall_friction_is_separate_from_grain_friction(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"material.friction_deg": 30.0,
                                                        "material.wall_friction_deg": 5.0}))
    ctx = deck.context(scene)
    mu = ctx["friction"]
    assert float(mu[0][0]) == pytest.approx(0.57735, abs=1e-5)  # grain-grain tan 30
    assert float(mu[0][1]) == pytest.approx(0.087489, abs=1e-5)  # grain-bulldozer tan 5


def test_fill_lattice_is_reproducible_and_inside_the_box(tiny_dict):
    scene = scene_from_dict(tiny_dict)
    d = derive(scene)
    a, b = deck.fill_data(scene), deck.fill_data(scene)
    assert a == b
    other = deck.fill_data(scene_from_dict(apply_overrides(tiny_dict, {"model.seed": 4})))
    assert other != a
    rows = [line.split() for line in a.split("Atoms\n\n")[1].splitlines()]
    assert len(rows) == d.lattice_nx * d.lattice_nz
    diam = [float(r[2]) for r in rows]
    x = [float(r[4]) for r in rows]
    assert min(diam) >= d.diameter_min_m and max(diam) <= d.diameter_max_m
    assert min(x) - max(diam) / 2 > 0 and max(x) + max(diam) / 2 < scene.geometry.length_m


def test_triangle_harmonics_sum_to_the_stroke(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.waveform": "triangle"}))
    words = deck.motion_command(scene).split()
    n = int(words[words.index("order") + 1])
    amps = [float(w) for w in words[words.index("amplitude") + 1: words.index("amplitude") + 1 + n]]
    assert sum(-2 * a for a in amps) == pytest.approx(scene.bulldozer.amplitude_m, rel=1e-12)


def test_cylinders_deck_inserts_multisphere_bodies_between_plates(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"model.kind": "cylinders"}))
    d = derive(scene)
    text = deck.render_deck(scene)
    assert text.count("particletemplate/multisphere") == 5  # one per diameter class
    assert "fix integrate   all multisphere" in text and "nve/sphere" not in text and "setforce" not in text
    assert text.count("primitive type 4 yplane") == 2
    assert "insert/pack" in text and "orientation template" in text
    assert f"variable        iscore atom (id-1)%{d.spheres_per_grain}==0" in text
    assert "dump strobe     core custom" in text and "delete_atoms    group cut" in text
    assert "write_data" not in text
    assert "0 atoms" in deck.fill_data(scene) and "Atoms" not in deck.fill_data(scene)
    with pytest.raises(InvalidInput, match="multisphere"):
        deck.render_deck(scene, packing=True)


TURNED = {"model.kind": "cylinders", "grains.turned_fraction": 0.3, "grains.polydispersity": 0.04}


@pytest.mark.parametrize("length,end", [(None, None), (0.006, 2), (0.009, 6)])
def test_turned_cylinders_lie_along_x_as_rectangles_in_the_plane(tiny_dict, length, end):
    over = dict(TURNED, **({"grains.length_m": length} if length else {}), **({"model.end_spheres": end} if end else {}))
    scene = scene_from_dict(apply_overrides(tiny_dict, over))
    lay = cylinder_layout(scene)
    L, end = lay["length_m"], lay["end_spheres"]
    assert len(lay["turned"]) == len(lay["sizes"]) == 5
    for up, s in zip(lay["sizes"], lay["turned"]):
        dia = s["diameter_m"]
        xyz = np.array([p[:3] for p in s["spheres"]])
        r = np.array([p[3] for p in s["spheres"]])
        assert len(r) == len(up["spheres"]) == lay["spheres"]  # the same count: one core detection for both
        np.testing.assert_array_equal(xyz[0], 0.0)  # the central sphere first
        np.testing.assert_allclose(r, [p[3] for p in up["spheres"]])
        radial = np.hypot(xyz[:, 1], xyz[:, 2]) + r
        axial = np.abs(xyz[:, 0]) + r
        assert radial.max() == pytest.approx(dia / 2) and np.all(radial <= dia / 2 + 1e-12)
        assert axial.max() == pytest.approx(L / 2) and np.all(axial <= L / 2 + 1e-12)
        assert (np.abs(xyz[:, 1]) + r).max() == pytest.approx(dia / 2)  # spans d across the layer
        # the corners of the L x d rectangle in the mid-plane: a sphere at the top and the bottom of each end
        rim = np.isclose(axial, L / 2) & (np.arange(len(r)) >= lay["n_core"])
        assert rim.sum() == 2 * end
        for sx in (1, -1):
            for sz in (1, -1):
                corner = rim & (np.sign(xyz[:, 0]) == sx) & np.isclose(xyz[:, 1], 0) & np.isclose(xyz[:, 2] + sz * r, sz * dia / 2)
                assert corner.sum() == 1, (sx, sz)
        np.testing.assert_allclose(xyz.mean(axis=0), 0.0, atol=1e-15)
        assert s["mass_kg"] == up["mass_kg"]
        i_cross, _, _, i_axis, _, _ = up["inertia"]
        assert s["inertia"] == (i_axis, 0.0, 0.0, i_cross, 0.0, i_cross)
        assert s["number_fraction"] == pytest.approx(0.3 / 5) and up["number_fraction"] == pytest.approx(0.7 / 5)


def test_turned_cylinders_deck_inserts_both_families_by_number(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, TURNED))
    d = derive(scene)
    text = deck.render_deck(scene)
    ctx = deck.cylinders_context(scene, d)
    assert text.count("particletemplate/multisphere") == 10 and text.count("atom_type 6 ") == 5
    assert text.count("use_density tflag off on off") == 10 and text.count("atom_type 1 ") == 5  # every body turns about y only
    assert [f" type {k} mass" in text for k in range(1, 11)] == [True] * 10  # multisphere types 1..10
    numbers = np.array([s["mass_fraction"] / s["mass_kg"] for s in ctx["sizes"]])
    numbers /= numbers.sum()
    assert numbers[[s["turned"] for s in ctx["sizes"]]].sum() == pytest.approx(0.3)
    assert text.count("particledistribution/discrete") == 1 and text.count("insert/pack") == 1
    assert "group           coreturned intersect core turned" in text
    assert "EMBANKMENT stage=done grains=${ngrains} spheres=${nspheres} turned=${nturned}" in text
    assert "dump bodies     grains custom ${ncycle} bodies.dump" in text
    assert "coefficientFriction peratomtypepair 6" in text and "6 atom types" in deck.fill_data(scene)
    friction = deck.context(scene)["friction"]
    assert friction[5] == friction[0]  # turned grains: the grains' material against every type
    half_y = ctx["fill_region"][3]
    widest = max(s["diameter_m"] for s in ctx["sizes"] if s["turned"])
    assert half_y > 0 and half_y + widest / 2 < d.plate_y_m  # no turned body starts in a plate
    plain = deck.render_deck(scene_from_dict(apply_overrides(tiny_dict, {"model.kind": "cylinders"})))
    assert "peratomtypepair 5" in plain and "turned" not in plain
    assert plain.count("use_density tflag off on off") == plain.count("particletemplate/multisphere") == 5


@pytest.mark.parametrize("length,end", [(None, 3), (0.004, 2), (0.009, 5)])
def test_cylinder_spheres_fill_the_cylinder_and_reach_its_faces_and_edge(tiny_dict, length, end):
    over = {"model.kind": "cylinders", "model.end_spheres": end}
    if length:
        over["grains.length_m"] = length
    scene = scene_from_dict(apply_overrides(tiny_dict, over))
    lay = cylinder_layout(scene)
    L = lay["length_m"]
    assert len(lay["sizes"]) == 5 and lay["spheres"] == lay["n_core"] + 2 * end and lay["n_core"] % 2 == 1
    for s in lay["sizes"]:
        dia = s["diameter_m"]
        xyz = np.array([p[:3] for p in s["spheres"]])
        r = np.array([p[3] for p in s["spheres"]])
        assert len(r) == lay["spheres"]
        np.testing.assert_allclose(xyz[0], 0.0, atol=1e-15)  # the central sphere first: the dumped one
        radial = np.hypot(xyz[:, 0], xyz[:, 2]) + r
        axial = np.abs(xyz[:, 1]) + r
        assert radial.max() == pytest.approx(dia / 2) and np.all(radial <= dia / 2 + 1e-12)
        assert axial.max() == pytest.approx(L / 2) and np.all(axial <= L / 2 + 1e-12)
        assert np.sum(np.isclose(axial, L / 2) & (np.hypot(xyz[:, 0], xyz[:, 2]) > 0)) == 2 * end  # rims on both faces
        np.testing.assert_allclose(xyz.mean(axis=0)[[0, 2]], 0.0, atol=1e-15)  # balanced about the axis
        assert s["mass_kg"] == pytest.approx(scene.grains.density_kg_m3 * np.pi * dia**2 / 4 * L)
