"""Parallel efficiency of the cyclic stage: one scene on 1 and 2 MPI ranks, LIGGGHTS' timing
breakdown (Pair, Neigh, Comm, Outpt, Other) of the cyclic stage's runs from log.liggghts.

Needs a quiet machine with at least 2 free cores (others' processes bias the 2-rank run most):
the issue's goal is a cyclic-stage efficiency >= 0.9 on 2 ranks from 1500 grains up. Both runs
start from one settled pile (`packing`), so only the cyclic stage is compared; the ranks
alternate over the repeats.

    PYTHONPATH=. .venv/bin/python bench/bench_parallel.py --scene runs/speed-vs-error-base.toml \
        --set geometry.length_m=0.3 --set geometry.height_m=0.12 --cycles 2 --repeats 2
"""
from __future__ import annotations

import argparse
import json
import re
import statistics
import tempfile
from pathlib import Path

from liggghts_driver.runfolder import LOG_FILE, SETTLED_FILE
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import apply_overrides, load_scene, scene_from_dict

LOOP = re.compile(r"^Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
PART = re.compile(r"^(Pair|Neigh|Comm|Outpt|Modify|Other)\s+time \(%\) = ([\d.eE+-]+)")


def cyclic_breakdown(log: Path) -> dict[str, float]:
    """Seconds per part over the runs of the cyclic stage: the runs after the last `stage=cycles`
    marker (one per checkpoint), summed."""
    text = log.read_text(errors="replace")
    text = text[text.rfind("EMBANKMENT stage=cycles"):]
    out: dict[str, float] = {}
    for line in text.splitlines():
        if m := LOOP.match(line):
            out["loop"] = out.get("loop", 0.0) + float(m.group(1))
        elif m := PART.match(line):
            out[m.group(1)] = out.get(m.group(1), 0.0) + float(m.group(2))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="runs/demo.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (JSON value)")
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    base = load_scene(args.scene, {**overrides, "bulldozer.cycles": args.cycles})
    results: dict[int, list[dict]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        first = run_scene(base, tmp / "settle", progress=False)
        packing = tmp / "settle" / SETTLED_FILE
        for i in range(args.repeats):
            for np_ in ((1, 2) if i % 2 == 0 else (2, 1)):
                scene = scene_from_dict(apply_overrides(base.to_dict(), {"numerics.np": np_}))
                run_scene(scene, tmp / f"np{np_}-{i}", progress=False, packing=packing)
                results[np_].append(cyclic_breakdown(tmp / f"np{np_}-{i}" / LOG_FILE))
    med = {n: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for n, rs in results.items()}
    print(f"{base.name}: {first['grains']} grains, {args.cycles} cycles, medians of {args.repeats}")
    print("ranks  " + "  ".join(f"{k:>8}" for k in med[1]))
    for n, parts in med.items():
        print(f"{n:>5}  " + "  ".join(f"{v:8.2f}" for v in parts.values()))
    speedup = med[1]["loop"] / med[2]["loop"]
    print(f"cyclic stage: speed-up {speedup:.2f}, parallel efficiency {speedup / 2:.2f}; "
          f"{med[1]['loop'] / args.cycles:.1f} s per cycle on 1 rank, {med[2]['loop'] / args.cycles:.1f} s on 2")


if __name__ == "__main__":
    main()
