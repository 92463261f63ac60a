"""The document the reproduction report is written into: `Doc` (its Markdown lines, the summary's
findings, the answers' table, the headline numbers of its .json and the figures with their
provenance, and the writing of the Markdown and the .json), the mark where the summary goes
(`SUMMARY_MARK`), and the numbers as text that more than one module's sections write: an ensemble
as mean +/- its Student-t 95% half-width, its 95% half-width alone, a calibrated angle and a
material's key in the .json.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from analysis.io.atomic import atomic_path, write_text_atomic
from analysis.io.store import jsonable
from analysis.physics.statistics import t_interval
from analysis.reports.answers import HEADER as ANSWER_HEADER
from analysis.reports.answers import Answer
from analysis.reports.context import Measured, _core_s

SUMMARY_MARK = "<!-- summary -->"


# numbers as text

def _ci(values) -> float:
    """Half-width of the Student-t 95% interval of the mean (n - 1 degrees of freedom)."""
    v = pd.Series(values, dtype=float).dropna()
    return t_interval(v).half_width if len(v) > 1 else float("nan")


def _pm(values) -> str:
    """mean +/- the half-width of its Student-t 95% interval, with n."""
    v = pd.Series(values, dtype=float).dropna()
    if v.empty:
        return "n/a"
    if len(v) == 1:
        return f"{v.iloc[0]:.3g} (n = 1)"
    ci = t_interval(v)
    return f"{ci.mean:.3g} +/- {ci.half_width:.2g} (n = {ci.n})"


def _angle(mat) -> str:
    """A calibrated phi with its t interval, or alone (one run)."""
    return _pm(mat["phi_values"]) if len(mat["phi_values"]) else f"{mat['phi']:.1f}"


def _material_tag(mat) -> str:
    """The .json key of a material: `base`, or `material[<setting>]` for each other one."""
    return "base" if mat["is_base"] else f"material[{mat['setting']}]"


# ---------------------------------------------------------------------------------------------
# the document

class Doc:
    """Markdown lines, the summary's findings, and figures with their provenance."""

    def __init__(self, m: Measured, fig_dir: Path, doc_dir: Path):
        self.m, self.fig_dir, self.lines, self.findings, self.numbers = m, fig_dir, [], [], []
        self.answers: list[Answer] = []
        self.rel = os.path.relpath(fig_dir, doc_dir)

    def h1(self, text):
        self.lines += [f"# {text}", ""]

    def h2(self, text):
        self.lines += [f"## {text}", ""]

    def h3(self, text):
        self.lines += [f"### {text}", ""]

    def p(self, text):
        self.lines += [text, ""]

    def finding(self, text):
        self.findings.append(text)

    def answer(self, answer: Answer):
        self.answers.append(answer)

    def number(self, key: str, values=None, unit: str = "", *, value=None, sd=None, se=None, dof=None,
               n=None, note=None, **extra):
        """A headline number for the .json summary: from an ensemble's `values` (mean, Student-t
        95% half-width, n), or a single `value` with its standard uncertainty `sd` or a fit's
        standard error `se` with `dof` degrees of freedom (the 95% half-width from t)."""
        entry = {"key": key, "unit": unit}
        if values is not None:
            v = pd.Series(values, dtype=float).dropna()
            entry["n"] = len(v)
            entry["mean"] = float(v.mean()) if len(v) else None
            entry["ci95_half_width"] = t_interval(v).half_width if len(v) > 1 else None
            entry["values"] = v.tolist()
        else:
            entry["value"] = value
            if sd is not None:
                entry["sd"] = sd
            if se is not None:
                entry["se"] = se
                entry["dof"] = dof
                entry["ci95_half_width"] = (float(stats.t.ppf(0.975, dof)) * se
                                            if dof is not None and dof >= 1 and np.isfinite(se) else None)
            if n is not None:
                entry["n"] = n
        if note:
            entry["note"] = note
        entry.update(extra)
        self.numbers.append(entry)

    def table(self, header, rows):
        self.lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        self.lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
        self.lines.append("")

    def caption(self, runs: pd.DataFrame):
        self.lines += [self.provenance(runs), ""]

    def figure(self, fig, name: str, title: str, runs: pd.DataFrame):
        self.fig_dir.mkdir(parents=True, exist_ok=True)
        path = self.fig_dir / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120)
        self.lines += [f"![{title}]({self.rel}/{name})", "", f"*{title}.* {self.provenance(runs)}", ""]

    def provenance(self, runs: pd.DataFrame) -> str:
        core = _core_s(runs)
        return (f"Runs: {len(runs)} ({', '.join(dict.fromkeys(runs['setting']))}; folders under "
                f"`{self.m.run_folders}/`). Model: {'; '.join(sorted(set(runs['model'])))}. Error: "
                "Student-t 95% over seeds, n stated; model error in speed-vs-error.md. Cost: "
                f"{core.sum():.0f} core-s of LIGGGHTS in all, median {core.median():.0f} core-s per run.")

    def runs_table(self):
        rows = []
        for setting, g in self.m.runs.groupby("setting", sort=False):
            wall = _core_s(g)
            band_i = pd.to_numeric(g.get("inertial_number_band_median", pd.Series(dtype=float)), errors="coerce")
            psi6 = pd.to_numeric(g.get("psi6_mean", pd.Series(dtype=float)), errors="coerce")
            psi6_max = pd.to_numeric(g.get("psi6_mean_max", pd.Series(dtype=float)), errors="coerce")
            needs = pd.to_numeric(g.get("wedge_needs_m", pd.Series(dtype=float)), errors="coerce")
            box = (f"{g['length_m'].iloc[0]:.3g} / {needs.iloc[0]:.3g}"
                   if "length_m" in g and needs.notna().any() else "n/a")
            rows.append([setting, len(g), int(g["n_grains"].median()), int(g["n_cycles"].iloc[0]),
                         int(g["steady_from_cycle"].iloc[0]), f"{wall.median():.0f}",
                         f"{pd.to_numeric(g['particle_steps_per_s']).median():.2g}", g["model"].iloc[0],
                         f"{band_i.median():.2g}" if band_i.notna().any() else "n/a",
                         f"{psi6.median():.2f} ({psi6_max.max():.2f})" if psi6.notna().any() else "n/a", box])
        self.h2("The runs")
        self.table(["setting", "runs", "grains", "cycles", "steady from cycle", "median core-s (all attempts)",
                    "particle-steps/s", "model", "inertial number in the band (median)",
                    "psi6, last frame: median (largest over the run)", "box / cyclic wedge needs (m)"], rows)
        self.p("psi6 is the mean over grains of the local hexatic order |psi6| (freud; 1 for a "
               "triangular lattice; the one-size lattice fill crystallised to 0.64-0.72); the box is the "
               "pile's length from the wall's rest position, the wedge's need is the stroke plus the "
               "reach of the Coulomb plane at alpha_cyclic to the surface at beta_cyclic for the "
               "scene's stated bulk friction (`liggghts_driver.flows.box`).")
        if self.m.missing:
            self.p(f"Not measured (not finished): {len(self.m.missing)} runs: "
                   + ", ".join(f"`{r}`" for r in self.m.missing[:12]) + (" ..." if len(self.m.missing) > 12 else ""))

    def answers_table(self) -> list[str]:
        """The answers as Markdown lines: a table, one row a question, and how to read it."""
        cells = [[c.replace("|", "/") for c in a.row()] for a in self.answers]
        return (["## The answers", "",
                 "Each of the paper's open questions this study's runs bear on: what they say, the test that "
                 "decides it, and where it stays open, the runs that would close it: the runs per ensemble "
                 "for which a two-sided test at 5% resolves the difference these runs show with 80% power "
                 "at their pooled spread (`analysis.reports.answers`), costed at the median core-seconds of "
                 "the runs concerned. A difference these runs show is itself uncertain: the runs it asks "
                 "for are what a real difference of that size would need.", "",
                 "| " + " | ".join(ANSWER_HEADER) + " |", "|" + "---|" * len(ANSWER_HEADER)]
                + ["| " + " | ".join(r) + " |" for r in cells] + [""])

    def write(self, path: Path):
        summary = [f"- {f}" for f in self.findings] or ["- (no section had the runs it needs)"]
        i = self.lines.index(SUMMARY_MARK)
        lines = self.lines[:i] + summary + self.lines[i + 1:]
        if self.answers:
            j = lines.index("## Summary")
            lines[j:j] = self.answers_table()
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, "\n".join(lines).rstrip() + "\n")
        summary = {"report": path.name, "study": self.m.study_name, "study_file": self.m.study_file,
                   "results": self.m.results, "runs_measured": len(self.m.runs),
                   "runs_missing": len(self.m.missing), "intervals": "Student-t 95%, n - 1 dof (ensembles)",
                   "answers": [a.as_dict() for a in self.answers], "findings": self.findings,
                   "numbers": self.numbers}
        write_text_atomic(path.with_suffix(".json"), json.dumps(jsonable(summary), indent=1) + "\n")
