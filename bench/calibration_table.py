"""The calibration of the demo pile: first-cycle phi and phi_w for several contact settings, and
phi against the stroke. (a) Runs the plan below (one-cycle runs of runs/demo.toml, one per seed,
through liggghts_driver.flows.calibrate.measure_angles), skipping every (setting, seed) whose
result file exists; each result is a small JSON file under runs/results/calibration/ (those of the
first rough face, whose lowest grain could pinch a small one against the floor, are kept in
face-v1/ and left out of the tables).
(b) Regenerates the tables of docs/calibration.md from those files alone.

    .venv/bin/python bench/calibration_table.py run [--jobs 2] [--only NAME ...] [--runs /tmp/calib-runs]
    .venv/bin/python bench/calibration_table.py tables            # prints the Markdown tables
    .venv/bin/python bench/calibration_table.py tables --write    # and puts them into docs/calibration.md (+ .json)
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.physics.calibration import cyclic_uncertainty, fit_angles, phi_from_ratio
from analysis.physics.coulomb import cyclic_solution
from analysis.physics.statistics import t_interval

SCENE = ROOT / "runs" / "demo.toml"
RESULTS = ROOT / "runs" / "results" / "calibration"
DOC = ROOT / "docs" / "calibration.md"
BEGIN, END = "<!-- tables: begin (bench/calibration_table.py tables --write) -->", "<!-- tables: end -->"

EIGHT = list(range(1, 9))
JAM_OVERLAP = 0.05  # a run whose largest overlap exceeds 5% of D (the driver warns above 1%) has a grain
# pinched by the rigid wall; its forces measure the pinch, not the packing, and it is left out
MU09 = 42.0  # friction_deg of a contact coefficient 0.9 (atan 0.9 = 41.99 deg)
# name -> (overrides of runs/demo.toml, seeds, table); the demo's material is contact friction
# 0.5 (26.6 deg), wall friction 10 deg, no rolling friction, stroke 10 mm.
PLAN: dict[str, tuple[dict, list[int], str]] = {
    "base": ({}, EIGHT, "friction"),
    "roll0.05": ({"material.rolling_friction": 0.05}, [1, 2, 3, 4], "friction"),
    "roll0.1": ({"material.rolling_friction": 0.1}, [1, 2, 3, 4], "friction"),
    "roll0.2": ({"material.rolling_friction": 0.2}, [1, 2, 3, 4], "friction"),
    "roll0.3": ({"material.rolling_friction": 0.3}, [1, 2, 3, 4], "friction"),
    "mu0.9-roll0.3": ({"material.friction_deg": MU09, "material.rolling_friction": 0.3}, EIGHT, "friction"),
    "mu0.9-roll0.3-wall20": ({"material.friction_deg": MU09, "material.rolling_friction": 0.3,
                              "material.wall_friction_deg": 20.0}, [1, 2, 3, 4], "friction"),
    "mu0.9-roll0.3-rough": ({"material.friction_deg": MU09, "material.rolling_friction": 0.3,
                             "bulldozer.rough_face": True}, list(range(1, 17)), "friction"),
    "mu0.9-roll0.3-rough-wall20": ({"material.friction_deg": MU09, "material.rolling_friction": 0.3,
                                    "material.wall_friction_deg": 20.0, "bulldozer.rough_face": True},
                                   [1, 2, 3, 4], "friction"),
    "mu0.9-roll0.3-rough-wall42": ({"material.friction_deg": MU09, "material.rolling_friction": 0.3,
                                    "material.wall_friction_deg": MU09, "bulldozer.rough_face": True},
                                   EIGHT, "friction"),
    # stronger than contact 0.9 with rolling 0.3: toward 2 phi + phi_w > 90 deg, outside the domain
    "mu0.9-roll0.6": ({"material.friction_deg": MU09, "material.rolling_friction": 0.6}, EIGHT, "friction"),
    "mu0.9-roll0.6-rough-wall42": ({"material.friction_deg": MU09, "material.rolling_friction": 0.6,
                                    "material.wall_friction_deg": MU09, "bulldozer.rough_face": True},
                                   EIGHT, "friction"),
    # phi against the stroke, base material (10 mm is the `base` setting)
    "stroke5": ({"bulldozer.amplitude_m": 0.005}, [1, 2, 3, 4], "stroke"),
    "stroke15": ({"bulldozer.amplitude_m": 0.015}, [1, 2, 3, 4], "stroke"),
    "stroke20": ({"bulldozer.amplitude_m": 0.020}, [1, 2, 3, 4], "stroke"),
    "stroke25": ({"bulldozer.amplitude_m": 0.025}, [1, 2, 3, 4], "stroke"),
    "stroke30": ({"bulldozer.amplitude_m": 0.030}, [1, 2, 3, 4], "stroke"),
    # the 20 mm stroke at half the wall speed: is the fall of phi with the stroke a rate effect?
    "stroke20-T2": ({"bulldozer.amplitude_m": 0.020, "bulldozer.period_s": 2.0}, [1, 2, 3, 4], "rate"),
}
KEEP = ("phi_from_ratio_deg", "phi_deg", "phi_w_deg", "ratio", "ratio_rel", "P_passive_N", "P_active_N",
        "P_passive_rel", "P_active_rel", "h0_m", "h_push_m", "h_pull_m", "bulk_density_kg_m3",
        "wall_friction_contact_deg")


def result_path(name: str, seed: int) -> Path:
    return RESULTS / f"{name}-seed{seed}.json"


def run_one(name: str, overrides: dict, seed: int, runs_root: str) -> str:
    """One one-cycle run of the demo pile with `overrides` and `seed`; writes its result file."""
    from liggghts_driver.flows.calibrate import measure_angles
    from liggghts_driver.scene import apply_overrides, load_scene, scene_from_dict

    scene = scene_from_dict(apply_overrides(load_scene(SCENE).to_dict(), {**overrides, "model.seed": seed}))
    out = Path(runs_root) / name
    t0 = time.perf_counter()
    try:
        row, error = measure_angles(scene, out, seeds=1)["runs"][0], None
    except ValueError as exc:  # the run finished but its forces fit no wedge (e.g. a pull force <= 0)
        row, error = raw_forces(out / f"seed{seed}"), f"{type(exc).__name__}: {exc}"
    elapsed = time.perf_counter() - t0
    manifest = json.loads((out / f"seed{seed}" / "manifest.json").read_text())
    record = {"setting": name, "scene": str(SCENE.relative_to(ROOT)), "overrides": overrides, "seed": seed,
              "cycles": 1, "amplitude_m": scene.bulldozer.amplitude_m,
              "grains": manifest.get("derived", {}).get("grains") or manifest.get("grains"),
              "liggghts_wall_s": manifest.get("wall_s"), "total_wall_s": round(elapsed, 2),
              "max_overlap_rel": manifest.get("max_overlap_rel"),
              **{k: row.get(k) for k in KEEP}, "error": error}
    RESULTS.mkdir(parents=True, exist_ok=True)
    result_path(name, seed).write_text(json.dumps(record, indent=1) + "\n")
    phi = row.get("phi_from_ratio_deg")
    return f"{name} seed {seed}: " + (f"phi(ratio) = {phi:.1f} deg" if phi is not None else error) + f", {elapsed:.0f} s"


def raw_forces(folder: Path) -> dict:
    """The first cycle's wall forces (N) of a finished run whose angles could not be measured."""
    from analysis.io.h5md import load
    from analysis.physics.calibration import first_cycle_forces
    from liggghts_driver.runfolder import hdf5_path

    run = load(hdf5_path(folder))
    P_p, P_a = first_cycle_forces(run.force, int(run.manifest["derived"]["steps_per_half_cycle"]))
    return {"P_passive_N": P_p, "P_active_N": P_a, "ratio": P_p / P_a if P_a else None,
            "wall_friction_contact_deg": run.manifest["scene"]["material"]["wall_friction_deg"]}


def run_plan(jobs: int, only: list[str] | None, runs_root: str) -> None:
    todo = [(n, ov, s) for n, (ov, seeds, _) in PLAN.items() if not only or n in only
            for s in seeds if not result_path(n, s).exists()]
    print(f"{len(todo)} runs to do", flush=True)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_one, n, ov, s, runs_root): (n, s) for n, ov, s in todo}
        for f in as_completed(futures):
            try:
                print(f.result(), flush=True)
            except Exception as exc:  # noqa: BLE001 -- a failed run is reported and left without a result file
                print(f"{futures[f]}: FAILED {type(exc).__name__}: {exc}", flush=True)


# ---------------------------------------------------------------- tables from the result files
def load_results() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for p in sorted(RESULTS.glob("*.json")):
        r = json.loads(p.read_text())
        out.setdefault(r["setting"], []).append(r)
    return out


def fmt(iv, digits=1) -> str:
    if iv.half_width is None:
        return f"{iv.mean:.{digits}f} (no interval)"
    return f"{iv.mean:.{digits}f} +/- {iv.half_width:.{digits}f}"


def t95(n: int) -> float:
    return float(stats.t.ppf(0.975, n - 1))


def summarise(all_rows: list[dict]) -> dict:
    """Intervals over the runs whose angles were measured (`n`), out of `runs`."""
    rows = [r for r in all_rows if r.get("phi_from_ratio_deg") is not None
            and (r.get("max_overlap_rel") or 0.0) <= JAM_OVERLAP]
    if not rows:
        return {"n": 0, "runs": len(all_rows)}
    n = len(rows)
    phi_r = t_interval([r["phi_from_ratio_deg"] for r in rows])
    wall = rows[0]["wall_friction_contact_deg"]
    joint = fit_angles([r["P_passive_rel"] for r in rows], [r["P_active_rel"] for r in rows])
    s = {"n": n, "runs": len(all_rows), "phi_ratio": phi_r, "wall": wall, "joint": joint,
         "ratio": t_interval([r["ratio_rel"] for r in rows]),
         # phi from the force ratio in newtons: both forces over the same height (the settled h0)
         "phi_raw": t_interval([phi_from_ratio(r["ratio"], r["wall_friction_contact_deg"]) for r in rows]),
         "Pp": t_interval([r["P_passive_rel"] for r in rows]), "Pa": t_interval([r["P_active_rel"] for r in rows]),
         "h0": t_interval([r["h0_m"] for r in rows]), "h_push": t_interval([r["h_push_m"] for r in rows]),
         "h_pull": t_interval([r["h_pull_m"] for r in rows]),
         "Pp_N": t_interval([r["P_passive_N"] for r in rows]), "Pa_N": t_interval([r["P_active_N"] for r in rows]), "wall_s": float(np.mean([r["total_wall_s"] for r in all_rows]))}
    # beta_cyclic from the ratio's phi at the contact wall friction (phi's SE propagated)
    try:
        cu = cyclic_uncertainty(phi_r.mean, wall, [[(phi_r.se or 0.0) ** 2, 0.0], [0.0, 0.0]])
        s["beta_ratio"] = (cu["beta_cyclic_deg"], cu["beta_cyclic_deg_sd"])
    except ValueError:
        s["beta_ratio"] = None
    # beta_cyclic from the joint fit and its covariance
    s["beta_joint"] = None
    if not joint["at_bound"] and joint["covariance"] is not None:
        try:
            cu = cyclic_uncertainty(joint["phi_deg"], joint["phi_w_deg"], joint["covariance"])
            s["beta_joint"] = (cu["beta_cyclic_deg"], cu["beta_cyclic_deg_sd"])
        except ValueError:
            pass
    return s


def n_cell(s) -> str:
    return f"{s['n']}" if s["n"] == s["runs"] else f"{s['n']} of {s['runs']}"


def beta_cell(b, n) -> str:
    if b is None:
        return "none"
    return f"{b[0]:.1f} +/- {b[1]:.1f} (95%: +/- {t95(n) * b[1]:.1f})"


def domain_cell(phi, phi_w) -> str:
    return f"{2 * phi + phi_w:.0f}" + ("" if cyclic_solution(phi, phi_w).alpha_deg is not None else " (outside)")


def describe(ov: dict) -> tuple[str, str, str, str]:
    mu = math.tan(math.radians(ov.get("material.friction_deg", 26.6)))
    return (f"{mu:.1f}", f"{ov.get('material.rolling_friction', 0.0):g}",
            f"{ov.get('material.wall_friction_deg', 10.0):g}", "rough" if ov.get("bulldozer.rough_face") else "flat")


def tables() -> str:
    res = load_results()
    lines = ["### Friction settings (stroke 10 mm, x0/h0 = 0.17, first cycle)", "",
             ("Mean +/- 95% Student-t half-width over n seeds; the joint fit's +/- is t(n-1) times its "
             "standard error; beta_cyclic +/- its propagated standard uncertainty (95% in brackets)."), "",
             ("| setting | contact mu | rolling | wall (deg) | face | n | phi, ratio (deg) | 2 phi + wall | beta_cyclic at (phi, wall) | "
             "phi, joint (deg) | phi_w, joint (deg) | 2 phi + phi_w, joint | beta_cyclic, joint (deg) | s per run |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, (ov, _, kind) in PLAN.items():
        if kind != "friction" or name not in res:
            continue
        s = summarise(res[name])
        if not s["n"]:
            lines.append(f"| {name} | {' | '.join(describe(ov))} | 0 of {s['runs']} | " + " | ".join(["-"] * 8) + " |")
            continue
        j = s["joint"]
        jp = (f"{j['phi_deg']:.1f} +/- {j['phi_half_width_deg']:.1f}" if j["phi_half_width_deg"] is not None
              else f"{j['phi_deg']:.1f}") + (" (at bound)" if j["at_bound"] else "")
        jw = (f"{j['phi_w_deg']:.1f} +/- {j['phi_w_half_width_deg']:.1f}" if j["phi_w_half_width_deg"] is not None
              else f"{j['phi_w_deg']:.1f}")
        lines.append(f"| {name} | {' | '.join(describe(ov))} | {n_cell(s)} | {fmt(s['phi_ratio'])} | "
                     f"{domain_cell(s['phi_ratio'].mean, s['wall'])} | {beta_cell(s['beta_ratio'], s['n'])} | {jp} | {jw} | {domain_cell(j['phi_deg'], j['phi_w_deg'])} | "
                     f"{beta_cell(s['beta_joint'], s['n'])} | {s['wall_s']:.0f} |")
    lines += ["", ("Force levels behind the fits (units of rho_bulk g h^2/2 x thickness, h the height at the wall "
              "at the end of each half cycle; mean +/- 95% half-width):"), "",
              "| setting | n | P_passive | P_active | ratio of the two | settled h0 (mm) | phi from the ratio in N (deg) |",
              "|---|---|---|---|---|---|---|"]
    for name, (ov, _, kind) in PLAN.items():
        if kind == "friction" and name in res and summarise(res[name])["n"]:
            s = summarise(res[name])
            lines.append(f"| {name} | {n_cell(s)} | {fmt(s['Pp'], 2)} | {fmt(s['Pa'], 3)} | {fmt(s['ratio'], 1)} | "
                         f"{1e3 * s['h0'].mean:.1f} | {fmt(s['phi_raw'])} |")
    lines += ["", ("### phi against the stroke (base material: contact mu 0.5, wall 10 deg, no rolling friction; T = 1 s "
              "unless said)"), "",
              ("| stroke (mm) | x0/D | x0/h0 | n | phi, ratio (deg) | phi, joint (deg) | phi_w, joint (deg) | P_passive | P_active | "
              "h push / h pull (mm) | P_passive (N) | P_active (N) | phi from the ratio in N (deg) |"),
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    strokes = [("base", 0.01, 1.0)] + [(n, ov["bulldozer.amplitude_m"], ov.get("bulldozer.period_s", 1.0))
                                       for n, (ov, _, k) in PLAN.items() if k in ("stroke", "rate")]
    for name, x0, period in sorted(strokes, key=lambda t: (t[1], t[2])):
        if name not in res:
            continue
        label = f"{1e3 * x0:g}" + (f" (T = {period:g} s)" if period != 1.0 else "")
        s = summarise(res[name])
        j = s["joint"]
        jp = f"{j['phi_deg']:.1f}" + (f" +/- {j['phi_half_width_deg']:.1f}" if j["phi_half_width_deg"] else "") + \
             (" (at bound)" if j["at_bound"] else "")
        jw = f"{j['phi_w_deg']:.1f}" + (f" +/- {j['phi_w_half_width_deg']:.1f}" if j["phi_w_half_width_deg"] else "")
        lines.append(f"| {label} | {x0 / 0.005:g} | {x0 / s['h0'].mean:.2f} | {n_cell(s)} | {fmt(s['phi_ratio'])} | "
                     f"{jp} | {jw} | {fmt(s['Pp'], 2)} | {fmt(s['Pa'], 3)} | {1e3 * s['h_push'].mean:.1f} / {1e3 * s['h_pull'].mean:.1f} | "
                     f"{fmt(s['Pp_N'], 3)} | {fmt(s['Pa_N'], 4)} | {fmt(s['phi_raw'])} |")
    total = sum(r["total_wall_s"] for rows in res.values() for r in rows)
    nruns = sum(len(rows) for rows in res.values())
    lines += ["", (f"{nruns} one-cycle runs, {total / 60:.0f} min of wall time in all (one core each, "
              f"on a shared 2-core machine).")]
    return "\n".join(lines) + "\n"


def summary_json() -> dict:
    """Every setting's headline numbers with their 95% intervals and n (docs/calibration.json)."""
    def iv(x):
        return None if x is None else {"mean": x.mean, "ci95_half_width": x.half_width, "n": x.n}

    out = {"report": "calibration.md", "results": str(RESULTS.relative_to(ROOT)),
           "intervals": "Student-t 95%, n - 1 dof; joint fit: t(n-1) x its standard error", "settings": {}}
    for name, (ov, _, kind) in PLAN.items():
        rows = load_results().get(name)
        if not rows:
            continue
        s = summarise(rows)
        if not s["n"]:
            out["settings"][name] = {"overrides": ov, "n": 0, "runs": s["runs"]}
            continue
        j = s["joint"]
        out["settings"][name] = {
            "overrides": ov, "table": kind, "n": s["n"], "runs": s["runs"],
            "phi_from_ratio_deg": iv(s["phi_ratio"]), "wall_friction_contact_deg": s["wall"],
            "P_passive_rel": iv(s["Pp"]), "P_active_rel": iv(s["Pa"]),
            "joint": {"phi_deg": j["phi_deg"], "phi_half_width_deg": j["phi_half_width_deg"],
                      "phi_w_deg": j["phi_w_deg"], "phi_w_half_width_deg": j["phi_w_half_width_deg"],
                      "at_bound": j["at_bound"]},
            "beta_cyclic_ratio_deg": None if s["beta_ratio"] is None else
            {"value": s["beta_ratio"][0], "sd": s["beta_ratio"][1]},
            "beta_cyclic_joint_deg": None if s["beta_joint"] is None else
            {"value": s["beta_joint"][0], "sd": s["beta_joint"][1]}}
    return out


def write_doc(text: str) -> None:
    doc = DOC.read_text()
    if BEGIN not in doc or END not in doc:
        raise SystemExit(f"{DOC}: markers {BEGIN!r} and {END!r} not found")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + BEGIN + "\n\n" + text + "\n" + END + tail)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--jobs", type=int, default=2, help="LIGGGHTS processes at once (default 2)")
    r.add_argument("--only", nargs="*", help="settings of the plan to run (default all)")
    r.add_argument("--runs", default="/tmp/calib-runs", help="folder of the run folders (disposable)")
    t = sub.add_parser("tables")
    t.add_argument("--write", action="store_true", help=f"replace the tables in {DOC.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run_plan(args.jobs, args.only, args.runs)
    else:
        text = tables()
        print(text)
        if args.write:
            write_doc(text)
            DOC.with_suffix(".json").write_text(json.dumps(summary_json(), indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
