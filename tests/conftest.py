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
