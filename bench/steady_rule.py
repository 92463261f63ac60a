"""How early the until-steady rule stops, and at what bias: the rule replayed on the campaign's runs
that went on past their first steady check (the 5 and 10 mm strokes, read later with
`bulldozer.min_cycles`, and the second regime's flat start), from their per-cycle slope and peak
push force in the run folders' HDF5 files.

At each check a run could have made (every 5 cycles from the window + 1 on), each rule says whether
both series are steady over the last 20 cycles (`analysis.physics.transient.run_steady`, with the
slope's and the force's tolerances of `liggghts_driver.flows.steady`); the first check where it
does is that rule's stop. Its bias is the slope over the stop's window less the slope over the
run's last 20 cycles (the latest window measured, not a known steady value: where the runs still
rise there, the bias is a lower bound; a stop at the run's last check has none by construction, so
the stops before it are counted apart), per setting as mean +/- Student-t 95% with n. The rules:

- `as run`: the rule `until_steady` applies (band max(2 SD, tolerance), drift over the window
  beyond both the band and twice its standard error);
- `band = tolerance`: the same with the band at the tolerance alone (1 deg for the slope), so a run
  whose own scatter is wide no longer widens what counts as no change;
- `two windows`: `as run`, and the window's mean within the band of the 20 cycles before it (a
  rise too slow to show within one window shows between two; its first check is at 41 cycles).

Needs the run folders (untracked; the campaign's, on the machine that ran them); writes
docs/steady-rule.md and the per-run replay to docs/steady-rule.json, which survive it.

    .venv/bin/python bench/steady_rule.py [--write]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from analysis import read_analysis
from analysis.io.atomic import write_text_atomic
from analysis.physics.statistics import t_interval
from analysis.physics.transient import run_steady
from liggghts_driver.flows.steady import BAND_SD, tolerance, watched
from liggghts_driver.runfolder import hdf5_path, read_manifest

RUNS = Path("runs/campaign")
DOC = Path("docs/steady-rule.md")
WINDOW = 20
EVERY = 5
RULES = ("as run", "band = tolerance", "two windows")


def steady(s: pd.Series, name: str, rule: str) -> tuple[bool, float]:
    """Whether `s` (up to a check) is steady under `rule`, and its mean over the last window."""
    verdict = run_steady(s, WINDOW, band_sd=0.0 if rule == "band = tolerance" else BAND_SD,
                         tolerance=tolerance(name, s, WINDOW))
    ok = verdict["steady"]
    if ok and rule == "two windows":
        before = s.iloc[-2 * WINDOW:-WINDOW]
        ok = len(before) == WINDOW and abs(verdict["value"] - float(before.mean())) <= verdict["band"]
    return bool(ok), verdict["value"]


def replay(folder: Path) -> dict | None:
    m = read_manifest(folder) or {}
    b = (m.get("scene") or {}).get("bulldozer") or {}
    if m.get("status") != "done" or not b.get("until_steady") or b.get("cycles", 0) < 2 * WINDOW + 1:
        return None
    both = watched(read_analysis(hdf5_path(folder)))
    last = int(min(s.index.max() for s in both.values()))
    material = (m["scene"].get("material") or {})
    out = {"run": folder.name, "amplitude_mm": round(b["amplitude_m"] * 1e3, 3),
           "setting": f"x0 = {b['amplitude_m'] * 1e3:g} mm" + (
               f", contact friction {material['friction_deg']:g} deg" if material.get("friction_deg", 26.6) > 30 else ""),
           "cycles": last, "final_slope_deg": float(both["slope_deg"].loc[last - WINDOW + 1:last].mean())}
    for rule in RULES:
        stop = None
        for c in range(WINDOW + 1, last + 1, EVERY):
            verdicts = {name: steady(s.loc[:c], name, rule) for name, s in both.items()}
            if all(ok for ok, _ in verdicts.values()):
                stop = (c, verdicts["slope_deg"][1])
                break
        out[rule] = {"stop": stop[0] if stop else None,
                     "bias_deg": stop[1] - out["final_slope_deg"] if stop else None}
    return out


def table(rows: list[dict]) -> str:
    lines = ["| setting | runs | cycles run (median) | rule | stops (of the runs) | before the last check | "
             "stop cycle (median) | slope at the stop less the last window's (deg) |",
             "|---|---|---|---|---|---|---|---|"]
    frame = pd.DataFrame(rows)
    for setting, g in frame.groupby("setting", sort=False):
        for rule in RULES:
            stopped = [r for r in g.to_dict("records") if r[rule]["stop"] is not None]
            stops = [r[rule]["stop"] for r in stopped]
            early = sum(r[rule]["stop"] <= r["cycles"] - EVERY for r in stopped)
            bias = [r[rule]["bias_deg"] for r in stopped]
            ci = t_interval(bias) if len(bias) > 1 else None
            lines.append(f"| {setting} | {len(g)} | {g['cycles'].median():.0f} | {rule} | {len(stops)} of {len(g)} | "
                         f"{early} | "
                         + (f"{pd.Series(stops).median():.0f}" if stops else "-") + " | "
                         + (f"{ci.mean:+.2f} +/- {ci.half_width:.2f} (n = {ci.n})" if ci else "-") + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help=f"write {DOC} and its .json")
    args = ap.parse_args()
    rows = [r for f in sorted(RUNS.iterdir()) if f.is_dir() and (r := replay(f)) is not None]
    rows.sort(key=lambda r: (r["amplitude_mm"], r["setting"], r["run"]))
    text = table(rows)
    print(text)
    if args.write:
        head = ("# The until-steady rule, replayed\n\n" + __doc__.split("\n    .venv")[0]
                + "\n\nWritten by `.venv/bin/python bench/steady_rule.py --write` from "
                f"{len(rows)} runs under `{RUNS}/`.\n\n")
        write_text_atomic(DOC, head + text + "\n")
        write_text_atomic(DOC.with_suffix(".json"), json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
