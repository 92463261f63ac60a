"""Studies on a LocalCluster: parallel speedup, and what the packing cache saves.

1. Speedup: 8 small runs (seeds differ, so no packing is shared) as a study on 2 workers,
   against the same 8 runs through `run_scene` one after another, and against the same runs on
   two threads of one process without Dask (what the machine gives two processes at a time: on
   a shared machine, less than 2x), alternately, `--repeats` times. The study's time is end to
   end (cluster start and close included); an idle 2-worker cluster's start and close is
   measured too and reported apart.
2. Packing cache: a 4-point amplitude sweep (demo time scales: settle 0.4 s twice, T = 1 s,
   `--sweep-cycles` cycles) with and without the cache, on 1 and on 2 workers.

No post-processing runs (after=None): this measures the scheduling, not the analysis.

    .venv/bin/python bench/bench_study.py [--repeats 3] [--cycles 16] [--sweep-cycles 4]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from liggghts_driver.runner import read_manifest, run_scene, scene_hash
from liggghts_driver.scene import apply_overrides, scene_from_dict
from liggghts_driver.study import ClusterSpec, Study, StudyRun, open_client, run_id, run_study

SMALL = {  # about 150 grains
    "name": "small",
    "geometry": {"length_m": 0.1, "height_m": 0.04},
    "grains": {"diameter_m": 0.005, "polydispersity": 0.1, "density_kg_m3": 1100.0},
    "material": {"youngs_modulus_pa": 2.0e6, "poisson_ratio": 0.3, "restitution": 0.5,
                 "friction_deg": 26.6, "wall_friction_deg": 10.0},
    "bulldozer": {"amplitude_m": 0.005, "period_s": 0.5, "cycles": 4},
    "model": {"kind": "inplane", "seed": 3},
    "numerics": {"settle_s": 0.15},
}


def make_study(name: str, overrides: list[dict], base: dict, workers: int) -> Study:
    runs = []
    for o in overrides:
        scene = scene_from_dict(apply_overrides(base, o))
        runs.append(StudyRun(id=run_id(o, scene_hash(scene)), overrides=o, scene=scene))
    return Study(name=name, path=Path(name), base=Path("-"), runs=tuple(runs), cluster=ClusterSpec(workers=workers))


def timed(f) -> tuple[float, float]:
    """Wall seconds, and CPU seconds of this process and of its finished children (workers, LIGGGHTS)."""
    c0, t0 = _cpu(), time.perf_counter()
    f()
    return time.perf_counter() - t0, _cpu() - c0


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def speedup(repeats: int, cycles: int) -> None:
    base = apply_overrides(SMALL, {"bulldozer.cycles": cycles})
    study = make_study("speedup", [{"model.seed": s} for s in (3, 5, 7, 11, 13, 17, 19, 23)], base, workers=2)
    seq, par, threads = [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            seq.append(timed(lambda: [run_scene(r.scene, Path(tmp) / r.id, progress=False) for r in study.runs]))
        with tempfile.TemporaryDirectory() as tmp:
            par.append(timed(lambda: run_study(study, tmp, after=None, progress=False)))
        with tempfile.TemporaryDirectory() as tmp:
            threads.append(timed(lambda: _two_threads(study.runs, Path(tmp))))
    idle = [timed(_idle_cluster) for _ in range(repeats)]
    s, p, t, o = (_median(x) for x in (seq, par, threads, idle))
    print(f"speedup: 8 runs of {cycles} cycles, {repeats} repeats (wall s; CPU s)")
    print(f"  one after another   median {s[0]:6.2f} s  CPU {s[1]:6.2f} s   (all: {_all(seq)})")
    print(f"  study, 2 workers    median {p[0]:6.2f} s  CPU {p[1]:6.2f} s   (all: {_all(par)})")
    print(f"  2 threads, no Dask  median {t[0]:6.2f} s  CPU {t[1]:6.2f} s   (all: {_all(threads)})")
    print(f"  idle 2-worker cluster start + close  median {o[0]:.2f} s  CPU {o[1]:.2f} s")
    print(f"  speedup of the study {s[0] / p[0]:.2f}x (without the cluster start and close "
          f"{s[0] / (p[0] - o[0]):.2f}x); what the machine gave 2 threads meanwhile: {s[0] / t[0]:.2f}x")


def _two_threads(runs, tmp: Path) -> None:
    """The same runs on two threads of this process: the machine's ceiling for 2 at a time."""
    import threading

    halves = [runs[0::2], runs[1::2]]
    ts = [threading.Thread(target=lambda rs=rs: [run_scene(r.scene, tmp / r.id, progress=False) for r in rs])
          for rs in halves]
    for t in ts:
        t.start()
    for t in ts:
        t.join()


def _idle_cluster() -> None:
    with open_client(ClusterSpec(workers=2), 1, 2):
        pass


def packing(repeats: int, cycles: int) -> None:
    base = apply_overrides(SMALL, {"bulldozer.cycles": cycles, "bulldozer.period_s": 1.0, "numerics.settle_s": 0.4})
    sweep = [{"bulldozer.amplitude_m": a} for a in (0.002, 0.004, 0.006, 0.008)]
    print(f"packing cache: 4-point amplitude sweep, settle 2 x 0.4 s, {cycles} cycles of 1 s, {repeats} repeats")
    for workers in (1, 2):
        study = make_study(f"sweep{workers}", sweep, base, workers)
        times = {True: [], False: []}
        steps = {}
        for _ in range(repeats):
            for reuse in (True, False):
                with tempfile.TemporaryDirectory() as tmp:
                    times[reuse].append(timed(lambda: run_study(study, tmp, reuse_packing=reuse, after=None,
                                                                progress=False)))
                    steps[reuse] = sum(read_manifest(Path(tmp) / study.name / r.id)["particle_steps"] for r in study.runs)
        (w, wc), (wo, woc) = _median(times[True]), _median(times[False])
        print(f"  {workers} worker{'s' if workers > 1 else ''}: with the cache median {w:6.2f} s, CPU {wc:6.2f} s "
              f"(all: {_all(times[True])}); without {wo:6.2f} s, CPU {woc:6.2f} s (all: {_all(times[False])})")
        print(f"      wall saved {wo - w:+.2f} s ({(wo - w) / wo:+.0%}), CPU saved {woc - wc:+.2f} s ({(woc - wc) / woc:+.0%}), "
              f"particle-steps {steps[True]:.3g} vs {steps[False]:.3g} ({(steps[False] - steps[True]) / steps[False]:.0%} fewer)")


def _median(pairs) -> tuple[float, float]:
    return statistics.median(p[0] for p in pairs), statistics.median(p[1] for p in pairs)


def _all(pairs) -> str:
    return ", ".join(f"{w:.2f}" for w, _ in pairs)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=16, help="cycles of each speedup run (T = 0.5 s)")
    ap.add_argument("--sweep-cycles", type=int, default=4, help="cycles of each sweep run (T = 1 s)")
    args = ap.parse_args()
    speedup(args.repeats, args.cycles)
    packing(args.repeats, args.sweep_cycles)


if __name__ == "__main__":
    main()
