"""drive = box: the whole box shaken by the wall's x(t), followed in its frame (a second gravity,
-x''(t) along x); the wall stays at rest in it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from liggghts_driver.deck import render_deck
from liggghts_driver.derived import derive
from liggghts_driver.runfolder import FORCE_FILE
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import scene_from_dict


def _shaken(tiny_dict, **bulldozer):
    # peak box acceleration (x0/2) w^2 = 2.8 m/s^2, 0.29 g: below the floor's friction, the pile rides
    # the box and presses the wall when the box accelerates away from it
    tiny_dict["bulldozer"].update({"amplitude_m": 0.036, "period_s": 0.5, "cycles": 2, "drive": "box", **bulldozer})
    return scene_from_dict(tiny_dict)


def test_the_deck_shakes_the_grains_and_keeps_the_wall_still(tiny_dict):
    scene = _shaken(tiny_dict)
    deck = render_deck(scene)
    assert "move/mesh" not in deck
    w = 2 * math.pi / 0.5
    line = next(x for x in deck.splitlines() if x.startswith("variable        shake equal"))
    amplitude = float(line.split()[3].split("*cos(")[0])
    assert amplitude == pytest.approx(-0.036 / 2 * w**2, rel=1e-9)
    assert f"*step*{derive(scene).timestep_s:.17g})" in line
    assert "fix shake       all gravity v_shake vector 1.0 0.0 0.0" in deck


def test_a_shaken_box_presses_its_pile_on_the_still_wall_in_phase_with_the_box(tiny_dict, tmp_path):
    scene = _shaken(tiny_dict)
    manifest = run_scene(scene, tmp_path / "run")
    assert manifest["status"] == "done", manifest
    step, t, wall_x, P = np.loadtxt(tmp_path / "run" / FORCE_FILE, usecols=(0, 1, 2, 3)).T
    assert np.all(wall_x == 0.0)
    w = 2 * math.pi / scene.bulldozer.period_s
    a0 = scene.bulldozer.amplitude_m / 2 * w**2
    pile_mass_kg = manifest["grains"] * derive(scene).grain_mass_kg
    # cos(wt) > 0: the box accelerates away from the wall (+x), the inertial force drives the pile onto it
    pressed, released = P[np.cos(w * t) > 0.7].mean(), P[np.cos(w * t) < -0.7].mean()
    swing = (pressed - released) / (pile_mass_kg * a0)
    # the whole swing of the inertial force is 2 M a0 (times the mean |cos| over the two windows, 0.9);
    # the floor and the far wall carry a part of it
    assert 0.2 < swing < 1.8, (pressed, released, pile_mass_kg * a0)
