"""The prescribed steady roll the analysis tests recover: psi = A sin(pi x / L) sin(pi z / H)."""
from __future__ import annotations

import numpy as np

L, H = 0.10, 0.06  # m, extent of the roll
A = 1.0e-5  # m^2 per cycle, stream-function amplitude (u up to 5e-4 m/cycle)


def psi_roll(x, z):
    return A * np.sin(np.pi * x / L) * np.sin(np.pi * z / H)


def roll_velocity(x, z):
    """u = dpsi/dz, w = -dpsi/dx, m per cycle."""
    u = A * np.pi / H * np.sin(np.pi * x / L) * np.cos(np.pi * z / H)
    w = -A * np.pi / L * np.cos(np.pi * x / L) * np.sin(np.pi * z / H)
    return u, w
