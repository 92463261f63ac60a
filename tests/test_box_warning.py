"""`embankment deck` and `run` warn when the box cuts the Coulomb wedge of the cyclic solution."""
from __future__ import annotations

import subprocess
import sys

import tomllib

from analysis.physics.coulomb import box_holds_cyclic_wedge
from liggghts_driver.flows.box import wedge_warning
from liggghts_driver.scene import apply_overrides, scene_from_dict


def scene(tiny_dict, **material):
    return scene_from_dict(apply_overrides(tiny_dict, {f"material.{k}": v for k, v in material.items()}))


def test_a_box_shorter_than_the_wedge_is_named_with_the_length_needed(tiny_dict):
    s = scene(tiny_dict, bulk_friction_deg=30.0)
    need = box_holds_cyclic_wedge(0.1, 0.04, 30.0, 10.0, stroke_m=0.005).length_needed_m
    assert need > 0.1
    text = wedge_warning(s)
    assert "the Coulomb wedge" in text and "reaches the far wall" in text and f"{need:.3g} m needed" in text


def test_no_warning_when_the_wedge_fits_or_phi_is_unknown(tiny_dict):
    assert wedge_warning(scene(tiny_dict, bulk_friction_deg=12.0)) is None
    assert wedge_warning(scene(tiny_dict)) is None
    assert wedge_warning(scene(tiny_dict, bulk_friction_deg=45.0)) is None  # 2 phi + phi_w >= 90: no cyclic wedge


def test_deck_command_warns_on_stderr(tiny_dict, tmp_path):
    path = tmp_path / "short.toml"
    lines = []
    data = apply_overrides(tiny_dict, {"material.bulk_friction_deg": 30.0})
    lines.append(f'name = "{data.pop("name")}"')
    for table, values in data.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"' for k, v in values.items()]
    path.write_text("\n".join(lines) + "\n")
    assert tomllib.loads(path.read_text())["material"]["bulk_friction_deg"] == 30.0
    out = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "deck", str(path)],
                         capture_output=True, text=True, check=True)
    assert "reaches the far wall" in out.stderr and out.stdout.startswith("# LIGGGHTS deck")
