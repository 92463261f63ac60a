"""Shared fixtures: tiny scenes that LIGGGHTS runs in seconds."""
from __future__ import annotations

import copy
import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

TINY = {
    "name": "tiny",
    "geometry": {"length_m": 0.1, "height_m": 0.04},
    "grains": {"diameter_m": 0.005, "polydispersity": 0.1, "density_kg_m3": 1100.0},
    "material": {"youngs_modulus_pa": 2.0e6, "poisson_ratio": 0.3, "restitution": 0.5,
                 "friction_deg": 26.6, "wall_friction_deg": 10.0},
    "bulldozer": {"amplitude_m": 0.005, "period_s": 0.5, "cycles": 1},
    "model": {"kind": "inplane", "seed": 3},
    "numerics": {"settle_s": 0.15},
}


@pytest.fixture
def tiny_dict():
    """A scene of about 150 grains and one cycle, as the dict of its TOML tables."""
    return copy.deepcopy(TINY)


# A pile of about 500 grains with contacts on, one cycle (3 frames): LIGGGHTS takes some 3 s.
CONTACT_PILE = {
    "name": "contact-pile",
    "geometry": {"length_m": 0.16, "height_m": 0.05},
    "grains": {"diameter_m": 0.004, "polydispersity": 0.1, "density_kg_m3": 1100.0},
    "material": {"youngs_modulus_pa": 5.0e6, "poisson_ratio": 0.3, "restitution": 0.5,
                 "friction_deg": 26.6, "wall_friction_deg": 10.0, "bulk_friction_deg": 24.0},
    "bulldozer": {"amplitude_m": 0.004, "period_s": 0.5, "cycles": 1},
    "model": {"kind": "inplane", "seed": 3},
    "numerics": {"settle_s": 0.25},
    "output": {"contacts": True},
}


@pytest.fixture(scope="session")
def contact_run(tmp_path_factory):
    """The run folder of CONTACT_PILE, run once per session and post-processed as `embankment
    run` does (ingest, analysis, figures). Tests that change it work on a copy."""
    from liggghts_driver.flows.postprocess import after_run
    from liggghts_driver.runner import run_scene
    from liggghts_driver.scene import scene_from_dict

    out = tmp_path_factory.mktemp("contact-run")
    manifest = run_scene(scene_from_dict(copy.deepcopy(CONTACT_PILE)), out, after=after_run)
    assert manifest["status"] == "done", manifest
    return out
