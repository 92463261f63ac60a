"""Time the coarse-graining of stress: 6000 grains x 20 000 contacts x 100 frames (synthetic).

    taskset -c 0 .venv/bin/python bench/bench_stress.py [--grains N] [--contacts C] [--frames F]
        [--repeat R] [--cell 0.5] [--width 1.0] [--quadrature 4]

Grains sit on a jittered square lattice (diameter 4 mm, a 2:5 pile); contacts join random
neighbours, and the grains of the first column touch a wall at x = 0. Each repetition runs
`coarse_grain_frames` over every frame (density, momentum, kinetic, contact and boundary
stress); the median wall time is printed with the grid and kernel used.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import math
import statistics
import time

import numpy as np

from analysis.physics.stress import coarse_grain_frames, make_grid

D_M = 0.004
THICKNESS_M = 0.004


def synthetic_frames(n_grains: int, n_contacts: int, n_frames: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    nz = max(2, round(math.sqrt(n_grains * 0.4)))
    nx = int(np.ceil(n_grains / nz))
    ix, iz = np.divmod(np.arange(n_grains), nz)
    mass = np.full(n_grains, 1100.0 * np.pi * (D_M / 2) ** 2 * THICKNESS_M)
    steps = np.array([[1, 0], [0, 1], [1, 1], [1, -1]])
    frames = []
    for _ in range(n_frames):
        x = (ix + 0.5 + rng.uniform(-0.05, 0.05, n_grains)) * D_M
        z = (iz + 0.5 + rng.uniform(-0.05, 0.05, n_grains)) * D_M
        grains = {"x": x, "z": z, "vx": rng.normal(0, 1e-3, n_grains), "vz": rng.normal(0, 1e-3, n_grains),
                  "mass": mass}
        i = rng.integers(0, n_grains, n_contacts)
        step = steps[rng.integers(0, len(steps), n_contacts)]
        jx, jz = np.clip(ix[i] + step[:, 0], 0, nx - 1), np.clip(iz[i] + step[:, 1], 0, nz - 1)
        j = np.minimum(jx * nz + jz, n_grains - 1)
        pairs = {"x_i": x[i], "z_i": z[i], "x_j": x[j], "z_j": z[j],
                 "fx": rng.normal(0, 0.05, n_contacts), "fz": rng.normal(0, 0.05, n_contacts)}
        first = np.flatnonzero(ix == 0)
        walls = {"x": x[first], "z": z[first], "cx": np.zeros(first.size), "cz": z[first],
                 "fx": rng.uniform(0, 0.1, first.size), "fz": rng.normal(0, 0.01, first.size)}
        frames.append((grains, pairs, walls))
    return frames, (nx * D_M, nz * D_M)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=6000)
    p.add_argument("--contacts", type=int, default=20000)
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--cell", type=float, default=0.5, help="cell size in grain diameters")
    p.add_argument("--width", type=float, default=1.0, help="kernel width w in grain diameters")
    p.add_argument("--quadrature", type=int, default=4, help="Gauss-Legendre points per branch")
    args = p.parse_args()
    frames, (length, height) = synthetic_frames(args.grains, args.contacts, args.frames)
    grid = make_grid((0, length), (0, height), diameter_m=D_M, cell_diameters=args.cell,
                     width_diameters=args.width, thickness_m=THICKNESS_M, quadrature_points=args.quadrature)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        out = coarse_grain_frames(grid, frames)
        times.append(time.perf_counter() - t0)
    nz, nx = grid.shape
    print(f"{args.grains} grains x {args.contacts} contacts x {args.frames} frames, grid {nz} x {nx} "
          f"(cell {args.cell} D, w {args.width} D, {args.quadrature} quadrature points): "
          f"median {statistics.median(times):.2f} s over {args.repeat} ({', '.join(f'{t:.2f}' for t in times)}), "
          f"{1e3 * statistics.median(times) / args.frames:.1f} ms per frame; "
          f"mean sigma_zz {np.nanmean(out['sigma_zz']):.3g} Pa")


if __name__ == "__main__":
    main()
