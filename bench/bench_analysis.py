"""Time the numeric analysis of a run: 6000 grains x 1000 frames (500 cycles, both extremes).

    taskset -c 0 .venv/bin/python bench/bench_analysis.py [--grains N] [--frames F] [--repeat R]

Builds a synthetic run (a steady roll with Gaussian steps, a wedge sliding on each push),
then times convection field, stream function, half-cycle fields, diffusion, surface series,
failure angles and wall force, and prints the median over the repetitions, stage by stage.
Then the same run through its HDF5 file: written once (not timed), then read, analysed whole
(`analysis.compute.compute`: everything above plus regions, tracks and bulk density) and
written back under /analysis.
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from analysis.physics.convection import (  # noqa: E402
    cycle_displacements,
    default_bin_size,
    divergence_ratio,
    grid_edges,
    half_cycle_displacements,
    mean_field,
    stream_function,
)
from analysis.physics.diffusion import (  # noqa: E402
    accumulated_paths,
    diffusion_coefficients,
    ensemble_msd,
    fluctuations,
    msd_per_grain,
)
from analysis.io.dumps import Frame  # noqa: E402
from analysis.io.h5md import H5MDWriter  # noqa: E402
from analysis.io.h5md import load  # noqa: E402
from analysis.compute import compute  # noqa: E402
from analysis.io.store import write_analysis  # noqa: E402
from analysis.physics.surface import failure_angles, surface_profiles, surface_slope  # noqa: E402
from analysis.physics.wallforce import force_per_cycle  # noqa: E402

RADIUS = 0.001               # m
LENGTH, HEIGHT = 0.15, 0.06  # m
STROKE = 0.004               # m, peak to peak
FRAMES_PER_CYCLE = 2


def synthetic_run(n_grains, n_frames, seed=0):
    """Positions (frames, grains, 3), radii, wall positions and a force series."""
    rng = np.random.default_rng(seed)
    n_cycles = n_frames // FRAMES_PER_CYCLE
    positions = np.empty((n_frames, n_grains, 3))
    p = rng.uniform([0, 0, 0], [LENGTH, 0.005, HEIGHT], size=(n_grains, 3))
    amplitude = 2e-5         # m^2 per cycle, stream function of the roll
    wedge = np.tan(np.radians(35))
    for f in range(n_frames):
        positions[f] = p
        x, z = p[:, 0], p[:, 2]
        if f % 2 == 0:       # push: the wedge above a 35 degree plane slides up along it
            step = np.zeros_like(p)
            above = z > x * wedge
            step[above, 0], step[above, 2] = 0.8 * STROKE, 0.8 * STROKE * wedge
        else:                # pull: back, plus the roll and noise for the whole cycle
            step = -(positions[f] - positions[f - 1])
            step[:, 0] += amplitude * np.pi / HEIGHT * np.sin(np.pi * x / LENGTH) * np.cos(
                np.pi * z / HEIGHT)
            step[:, 2] -= amplitude * np.pi / LENGTH * np.cos(np.pi * x / LENGTH) * np.sin(
                np.pi * z / HEIGHT)
            step[:, [0, 2]] += rng.normal(0, 3e-4, size=(n_grains, 2))
        p = p + step
        for axis, size in ((0, LENGTH), (2, HEIGHT)):
            p[:, axis] = size - np.abs(size - np.abs(p[:, axis]))
    radius = np.full(n_grains, RADIUS)
    wall_x = np.where(np.arange(n_frames) % 2, STROKE, 0.0)

    samples = 100
    cycle = np.repeat(np.arange(n_cycles), samples)
    phase = np.tile(2 * np.pi * np.arange(samples) / samples, n_cycles)
    force = pd.DataFrame({
        "step": np.arange(len(cycle)),
        "time_s": cycle + phase / (2 * np.pi),
        "wall_x_m": STROKE / 2 * (1 - np.cos(phase)),
        "P_N": 1.0 - 0.8 * np.cos(phase) + rng.normal(0, 0.05, len(cycle)),
        "cycle": cycle,
        "phase": phase,
    })
    return positions, radius, wall_x, force


def analysis_stages(positions, radius, wall_x, force):
    """The whole numeric analysis, as named stages run in order; each returns its result."""
    k = FRAMES_PER_CYCLE
    state = {}

    def field():
        state["start"], state["step"] = cycle_displacements(positions, k)
        state["edges"] = grid_edges(positions, default_bin_size(radius))
        state["field"] = mean_field(state["start"], state["step"], *state["edges"])

    def stream():
        return stream_function(state["field"]), divergence_ratio(state["field"])

    def halves():
        return [mean_field(*half_cycle_displacements(positions, k, half), *state["edges"])
                for half in ("push", "pull")]

    def diffusion():
        fluct = fluctuations(state["start"], state["step"], *state["edges"])
        grain_msd = msd_per_grain(accumulated_paths(fluct), max_lag=100)
        return ensemble_msd(grain_msd), diffusion_coefficients(grain_msd)

    def surface():
        edges = np.arange(state["edges"][0][0], state["edges"][0][-1] + 1e-12, 2 * RADIUS)
        h = surface_profiles(positions, radius, edges)
        centres = 0.5 * (edges[1:] + edges[:-1])
        return surface_slope(centres, h, wall_x, window_m=(0.005, 0.05), frames_per_cycle=k)

    def failure():
        return failure_angles(positions, wall_x, k)

    def wall_force():
        return force_per_cycle(force, 1500.0, HEIGHT, 0.005)

    return {"convection field": field, "stream function + divergence": stream,
            "push/pull fields": halves, "diffusion (fluctuations, MSD, D)": diffusion,
            "surface profile + beta series": surface, "failure angles": failure,
            "wall force per cycle": wall_force}


def write_h5(path, positions, radius, force, steps_per_half_cycle=50):
    """The synthetic run as an H5MD file, as ingest writes one."""
    n = positions.shape[1]
    box = np.array([[-0.01, LENGTH + 0.01], [-0.01, 0.01], [-0.01, 2 * HEIGHT]])
    ids, types = np.arange(1, n + 1), np.ones(n, np.int64)
    with H5MDWriter(path, timestep_s=1e-4) as out:
        for k, frame in enumerate(positions):
            out.add_frame(Frame(k * steps_per_half_cycle, box.copy(), {
                "id": ids, "type": types, "x": frame[:, 0], "y": frame[:, 1], "z": frame[:, 2],
                "radius": radius}))
        step = (force["cycle"] * 2 + force["phase"] / np.pi) * steps_per_half_cycle
        step = np.round(step).astype(np.int64)
        out.set_observable("wall_force", step, force[["P_N"]].to_numpy(), unit="N",
                           columns=json.dumps(["P_N"]))
        out.set_observable("wall_position", step, force["wall_x_m"].to_numpy(), unit="m",
                           columns=json.dumps(["wall_x_m"]))
        out.set_parameters(frames_per_cycle=FRAMES_PER_CYCLE,
                           steps_per_half_cycle=steps_per_half_cycle)


def summary_stages(path):
    """The whole analysis through the HDF5 file, as named stages run in order."""
    state = {}

    def read():
        state["run"] = load(path)

    def analyse():
        state["result"] = compute(state["run"])

    def store():
        write_analysis(path, state["result"])

    return {"read the HDF5 file": read, "summary.compute": analyse, "write /analysis": store}


def time_stages(make_stages, repeat):
    times = []
    for _ in range(repeat):
        row = {}
        for name, stage in make_stages().items():
            t0 = time.perf_counter()
            stage()
            row[name] = time.perf_counter() - t0
        times.append(row)
    return pd.DataFrame(times)


def report(title, times):
    print(title)
    for name, seconds in times.median().items():
        print(f"  {name:<34s} {seconds:7.3f} s")
    print(f"  {'total':<34s} {times.sum(axis=1).median():7.3f} s")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grains", type=int, default=6000)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()

    run = synthetic_run(args.grains, args.frames)
    times = time_stages(lambda: analysis_stages(*run), args.repeat)
    report(f"{args.grains} grains x {args.frames} frames, median of {args.repeat} runs, one core",
           times)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.h5"
        positions, radius, _, force = run
        write_h5(path, positions, radius, force)
        times = time_stages(lambda: summary_stages(path), args.repeat)
    report("through the HDF5 file (analysis.compute, no figures)", times)


if __name__ == "__main__":
    main()
