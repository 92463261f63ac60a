"""Cross-check the coarse-grained stress of `analysis.physics.stress` against LIGGGHTS' own
`fix continuum/weighted` on one run (docs/stress-crosscheck.md).

    .venv/bin/python bench/crosscheck_continuum_weighted.py RUN_DIR OUT_DIR [--width-diameters 0.5]

RUN_DIR: a finished run folder with output.contacts = true (its deck, fill and mesh are reused).
OUT_DIR: where the deck is run again with the fix (Gaussian kernel, standard deviation
`--width-diameters` grain diameters) and a per-grain dump of its stress tensor at the strobe
steps, for the settle stages and half a cycle. Then, at the interior grains (4 diameters off
the floor, the walls and the free surface), the fix's sigma_xx, sigma_zz, sigma_xz are
regressed on ours (interpolated at the grain centres from a grid of 1/8 diameter), and the
slope compared with the factor the fix's definitions predict (see the doc).
"""
import argparse
import math
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from analysis.io.contacts import read_contact_dump
from analysis.io.dumps import iter_frames
from analysis.physics.stress import coarse_grain_frame, make_grid

COMPONENTS = {"sigma_xx": 1, "sigma_xz": 3, "sigma_zz": 9}  # f_stressTensor_[k]: xx xy xz yx yy yz zx zy zz


def number(deck: str, name: str) -> float:
    return float(re.search(rf"^variable {name}\s+equal (\S+)", deck, re.MULTILINE).group(1))


def write_deck(run: Path, out: Path, width_m: float) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    for name in ("fill.data", "bulldozer.stl", "packing.data"):
        if (run / name).is_file():
            shutil.copy(run / name, out / name)
    deck = (run / "in.deck").read_text()
    radius = 3 * math.sqrt(2) * width_m  # the fix's Gaussian: exp(-9 r^2 / R^2), cut at R
    d_min = number(deck, "D") * 0.8  # polydispersity up to 20 %
    lines = deck.splitlines()
    first_wall = next(i for i, line in enumerate(lines) if "wall/gran" in line and line.startswith("fix"))
    # before the wall fixes, so that they store their contact forces for it
    lines[first_wall:first_wall] = [
        f"neigh_modify    contact_distance_factor {1.05 * radius / d_min:.4g}",
        f"fix cg all continuum/weighted kernel_radius {radius:.6g} kernel_type Gaussian compute stress"]
    strobe = next(i for i, line in enumerate(lines) if line.startswith("dump strobe"))
    columns = " ".join(f"f_stressTensor_[{k}]" for k in range(1, 10))
    lines[strobe + 1:strobe + 1] = [f"dump cgdump grains custom ${{nhalf}} cg.dump id x z {columns}",
                                    "dump_modify cgdump sort id"]
    text = "\n".join(lines) + "\n"
    text = re.sub(r"^(variable ncycle\s+equal )\S+", rf"\g<1>{int(number(deck, 'nhalf'))}", text, flags=re.MULTILINE)
    (out / "in.deck").write_text(text)
    return {"D": number(deck, "D"), "L": number(deck, "L"), "rho": number(deck, "rho"), "h0": number(deck, "h0"),
            "length": number(deck, "length")}


def compare(out: Path, p: dict, width_m: float) -> None:
    cg = {f.step: f.columns for f in iter_frames(out / "cg.dump")}
    strobe = {f.step: f.columns for f in iter_frames(out / "strobe.dump")}
    pairs = read_contact_dump(out / "contacts.dump", "pair")
    walls = read_contact_dump(out / "wall_contacts.dump", "wall")
    D, t = p["D"], p["L"]
    for step in sorted(cg):
        s, c = strobe[step], cg[step]
        grains = {"x": s["x"], "z": s["z"], "vx": s["vx"], "vz": s["vz"],
                  "mass": p["rho"] * math.pi * s["radius"] ** 2 * t}
        grid = make_grid((float(s["x"].min()) - D, float(s["x"].max()) + D), (0, float(s["z"].max()) + D),
                         diameter_m=D, cell_diameters=0.125, width_diameters=width_m / D, thickness_m=t)
        ours = coarse_grain_frame(grid, grains, pairs[step], walls[step])
        pr = pairs[step]
        branch = float(np.mean(np.hypot(pr["x_i"] - pr["x_j"], pr["z_i"] - pr["z_j"])))
        # the fix: 3D kernel over a layer of thickness t, a line integral in m (not over s in
        # [0, 1]), a factor 1/2 and tension positive; so ours = factor x theirs
        factor = -2 * math.sqrt(2 * math.pi) * width_m / (t * branch)
        top = float(s["z"].max())
        interior = (c["z"] > 4 * D) & (c["z"] < top - 4 * D) & (c["x"] > 4 * D) & (c["x"] < p["length"] - 4 * D)
        floor = (c["z"] < 1.5 * D) & (c["x"] > 4 * D) & (c["x"] < p["length"] - 4 * D)
        at = np.column_stack([c["z"], c["x"]])
        print(f"step {step}: {interior.sum()} interior grains, mean branch {branch * 1e3:.3f} mm, "
              f"predicted ours/theirs {factor:.1f}")
        for name, k in COMPONENTS.items():
            a = RegularGridInterpolator((grid.z_m, grid.x_m), ours[name], bounds_error=False)(at)
            b = c[f"f_stressTensor_[{k}]"]
            slope = float(np.dot(a[interior], b[interior]) / np.dot(b[interior], b[interior]))
            corr = float(np.corrcoef(a[interior], b[interior])[0, 1])
            near = float(np.median(a[floor] / (factor * b[floor]))) if name == "sigma_zz" else float("nan")
            print(f"  {name}: slope {slope:.1f} = {slope / factor:.3f} x predicted, correlation {abs(corr):.4f}, "
                  f"median ours {np.median(a[interior]):.4g} Pa" +
                  (f"; next to the floor ours / scaled theirs {near:.2f}" if name == "sigma_zz" else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--width-diameters", type=float, default=0.5)
    args = parser.parse_args()
    deck = (args.run / "in.deck").read_text()
    width = args.width_diameters * number(deck, "D")
    params = write_deck(args.run, args.out, width)
    start = time.perf_counter()
    with open(args.out / "screen.txt", "w") as screen:
        subprocess.run(["stdbuf", "-oL", "liggghts", "-in", "in.deck", "-log", "log.liggghts"], cwd=args.out,
                       stdout=screen, stderr=subprocess.STDOUT, check=True)
    print(f"LIGGGHTS with fix continuum/weighted: {time.perf_counter() - start:.1f} s")
    compare(args.out, params, width)


if __name__ == "__main__":
    main()
