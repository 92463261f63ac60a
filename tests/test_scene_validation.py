"""Invalid scenes are rejected before LIGGGHTS starts, each with a message naming key, value and rule."""
from __future__ import annotations

import copy
import subprocess
import sys

import pytest

from liggghts_driver.derived import derive
from liggghts_driver.errors import SceneError
from liggghts_driver.scene import apply_overrides, scene_from_dict
from tests.conftest import TINY

DELETE = object()

# (overrides by dotted key, the key the message must name, a fragment of the rule)
INVALID = [
    ({"name": DELETE}, "name", "is required"),
    ({"name": "two words"}, "name", "letters, digits"),
    ({"colour": "red"}, "colour", "unknown key or table"),
    ({"grains.shape": "cube"}, "[grains] shape", "unknown key"),
    ({"geometry": DELETE}, "[geometry]", "table is required"),
    ({"geometry.length_m": -0.1}, "[geometry] length_m", "(0, 1e3] m"),
    ({"geometry.height_m": "tall"}, "[geometry] height_m", "must be a number"),
    ({"grains.diameter_m": 0.0}, "[grains] diameter_m", "[1e-6, 1] m"),
    ({"grains.diameter_m": DELETE}, "[grains] diameter_m", "is required"),
    ({"grains.polydispersity": 0.6}, "[grains] polydispersity", "[0, 0.5)"),
    ({"material.friction_deg": 95.0}, "[material] friction_deg", "[0, 89)"),
    ({"material.wall_friction_deg": -5.0}, "[material] wall_friction_deg", "[0, 89)"),
    ({"material.poisson_ratio": 0.5}, "[material] poisson_ratio", "[0, 0.5)"),
    ({"material.restitution": 0.0}, "[material] restitution", "(0, 1]"),
    ({"material.youngs_modulus_pa": 10.0}, "[material] youngs_modulus_pa", "[1e4, 1e12]"),
    ({"material.rolling_friction": 1.5}, "[material] rolling_friction", "[0, 1)"),
    ({"bulldozer.amplitude_m": 0.06}, "[bulldozer] amplitude_m", "half the pile length"),
    ({"bulldozer.amplitude_m": -0.01}, "[bulldozer] amplitude_m", "[1e-9, 1e3] m"),
    ({"bulldozer.period_s": 0.0}, "[bulldozer] period_s", "[1e-6, 1e6] s"),
    ({"bulldozer.period_s": 0.02}, "[bulldozer] period_s", "must stay below g"),
    ({"bulldozer.cycles": 0}, "[bulldozer] cycles", "[1, 100000]"),
    ({"bulldozer.cycles": 2.5}, "[bulldozer] cycles", "must be an integer"),
    ({"bulldozer.waveform": "square"}, "[bulldozer] waveform", "cosine, triangle"),
    ({"bulldozer.drive": "floor"}, "[bulldozer] drive", "wall, box"),
    ({"bulldozer.drive": "box", "bulldozer.waveform": "triangle"}, "[bulldozer] drive", "needs waveform = cosine"),
    ({"bulldozer.drive": "box", "model.kind": "cylinders"}, "[bulldozer] drive", "inplane or plates only"),
    ({"model.kind": "3d"}, "[model] kind", "inplane, plates"),
    ({"model.seed": -1}, "[model] seed", "[0, 1e9)"),
    ({"model.kind": "plates", "grains.length_m": 0.01}, "[grains] length_m", "wider than the plate gap"),
    ({"geometry.length_m": 0.045, "geometry.height_m": 0.025}, "[geometry]", "at least 50 are needed"),
    ({"geometry.height_m": 0.01}, "[geometry] height_m", "at least 4 of the largest grains"),
    ({"numerics.timestep_s": 1e-3}, "[numerics] timestep_s", "of the Rayleigh time"),
    ({"numerics.rayleigh_fraction": 0.5}, "[numerics] rayleigh_fraction", "[0.01, 0.3]"),
    ({"numerics.np": 0}, "[numerics] np", "[1, 1024]"),
    ({"numerics.np": 64}, "[numerics] np", "at least 50 grains per process"),
    ({"output.dump_format": "gzip"}, "[output] dump_format", "text, binary"),
    ({"output.dump_columns": ["x", "y", "z"]}, "[output] dump_columns", "including id"),
    ({"output.force_samples_per_cycle": 7}, "[output] force_samples_per_cycle", "even integer"),
    ({"lid": {"mass_kg": -1.0}}, "[lid] mass_kg", "(0, 1e6] kg"),
    ({"lid": {"mass_kg": 0.1}, "geometry.length_m": 0.06, "geometry.height_m": 0.05, "bulldozer.amplitude_m": 0.03},
     "[lid] mass_kg", "the lid needs a pile longer"),
    ({"geometry.length_m": float("nan")}, "[geometry] length_m", "finite"),
    ({"geometry.initial_slope_deg": 60.0}, "[geometry] initial_slope_deg", "[-30, 45]"),
    ({"geometry.initial_slope_deg": 10.0, "lid": {"mass_kg": 0.02}}, "[geometry] initial_slope_deg", "with a lid"),
    ({"model.kind": "cylinders", "grains.length_m": 0.012}, "[grains] length_m", "[0.5, 2] grain diameters"),
    ({"model.kind": "cylinders", "model.plate_gap": 1.5}, "[model] plate_gap", "tilt out of the layer"),
    ({"model.kind": "cylinders", "numerics.np": 2}, "[numerics] np", "must be 1 for cylinders"),
    ({"model.kind": "cylinders", "lid": {"mass_kg": 0.02}}, "[lid] mass_kg", "not available with cylinders"),
    ({"model.kind": "cylinders", "model.end_spheres": 1}, "[model] end_spheres", "[2, 12]"),
    ({"model.end_spheres": 4}, "[model] end_spheres", "kind = cylinders only"),
    ({"grains.turned_fraction": 0.2}, "[grains] turned_fraction", "kind = cylinders only"),
    ({"model.kind": "plates", "grains.turned_fraction": 0.3}, "[grains] turned_fraction", "kind = cylinders only"),
    ({"model.kind": "cylinders", "grains.turned_fraction": 0.6}, "[grains] turned_fraction", "[0, 0.5]"),
    ({"model.kind": "cylinders", "grains.turned_fraction": -0.1}, "[grains] turned_fraction", "[0, 0.5]"),
    ({"model.kind": "cylinders", "grains.turned_fraction": "some"}, "[grains] turned_fraction", "must be a number"),
    # TINY's polydispersity 0.1 makes the largest grain 1.1 D, wider than the default gap of 1.05 L
    ({"model.kind": "cylinders", "grains.turned_fraction": 0.2}, "[grains] turned_fraction", "below the plate gap"),
    ({"model.kind": "cylinders", "grains.turned_fraction": 0.2, "grains.polydispersity": 0.0, "model.end_spheres": 3},
     "[model] end_spheres", "must be even with turned_fraction > 0"),
]


def _with(overrides: dict) -> dict:
    data = copy.deepcopy(TINY)
    for dotted, value in overrides.items():
        if value is DELETE:
            *tables, key = dotted.split(".")
            node = data
            for t in tables:
                node = node[t]
            del node[key]
        else:
            data = apply_overrides(data, {dotted: value})
    return data


def test_the_tiny_scene_is_valid():
    scene = scene_from_dict(copy.deepcopy(TINY))
    assert scene.model.kind == "inplane"
    assert 100 < derive(scene).n_grains_estimate < 300


@pytest.mark.parametrize("overrides,key,rule", INVALID, ids=[k + ":" + r for _, k, r in INVALID])
def test_invalid_scene_is_rejected_naming_key_value_and_rule(overrides, key, rule):
    with pytest.raises(SceneError) as err:
        scene_from_dict(_with(overrides), source="bad.toml")
    message = str(err.value)
    assert any(p[0] == key for p in err.value.problems), message
    assert rule in message
    assert message.count("bad.toml") >= 1


def test_every_invalid_case_has_its_own_message():
    messages = set()
    for overrides, _, _ in INVALID:
        with pytest.raises(SceneError) as err:
            scene_from_dict(_with(overrides))
        messages.add(str(err.value))
    assert len(messages) == len(INVALID)


def test_cylinders_accept_a_length_other_than_the_diameter_and_fit_the_gap_to_it():
    scene = scene_from_dict(_with({"model.kind": "cylinders", "grains.length_m": 0.006, "model.end_spheres": 4}))
    d = derive(scene)
    assert d.thickness_m == 0.006 and d.plate_y_m == pytest.approx(1.05 * 0.006 / 2)
    assert d.spheres_per_grain == 1 + 2 * 4  # L <= 1.5 d_min: one core sphere on the axis
    longer = derive(scene_from_dict(_with({"model.kind": "cylinders", "grains.length_m": 0.008})))
    assert longer.spheres_per_grain == 3 + 2 * 3  # a chain of three, at most c/2 apart


def test_turned_cylinders_fit_the_gap_across_their_diameter():
    scene = scene_from_dict(_with({"model.kind": "cylinders", "grains.turned_fraction": 0.25,
                                   "grains.polydispersity": 0.04}))
    d = derive(scene)
    assert scene.grains.diameter_m * 1.04 < 2 * d.plate_y_m
    assert d.turned_count == round(0.25 * d.fill_count) and d.spheres_per_grain == 1 + 2 * 4
    with pytest.raises(SceneError, match="below the plate gap"):
        scene_from_dict(_with({"model.kind": "cylinders", "grains.turned_fraction": 0.25,
                               "grains.polydispersity": 0.05}))
    assert derive(scene_from_dict(_with({"model.kind": "cylinders"}))).turned_count == 0


def test_all_problems_of_a_scene_are_listed_at_once():
    with pytest.raises(SceneError) as err:
        scene_from_dict(_with({"grains.diameter_m": -1.0, "material.restitution": 2.0, "model.kind": "x"}))
    keys = {p[0] for p in err.value.problems}
    assert {"[grains] diameter_m", "[material] restitution", "[model] kind"} <= keys


def test_cli_rejects_a_bad_scene_before_liggghts_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[geometry]\nlength_m = -1\nheight_m = 0.04\n')
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "run", str(bad), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "[geometry] length_m = -1: must lie within (0, 1e3] m" in proc.stderr
    assert "[grains]" in proc.stderr  # the missing tables are reported too
    assert not out.exists()


def test_a_file_that_is_not_toml_is_reported(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    from liggghts_driver.scene import load_scene

    with pytest.raises(SceneError, match="is not valid TOML"):
        load_scene(bad)


def test_the_scene_reference_in_docs_is_current():
    from pathlib import Path

    from liggghts_driver.scene import scene_reference

    assert (Path(__file__).parent.parent / "docs" / "scene.md").read_text() == scene_reference()
