"""What the reproduction report is written from and what its sections share about the runs:
`Measured` (the measured runs with their per-cycle tables and analyses, and the calibration and
shaken-pile runs read apart from them), `Context` (the ensembles the sections share), `calibrate`
(each material's phi from its runs or its own calibration, with Coulomb's prediction and the
uncertainty of beta_cyclic), and small helpers on runs: the starts of question 1, a run's slope per
cycle, its core-seconds over all attempts, and the standard error of an ensemble's mean.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from analysis.physics.calibration import cyclic_uncertainty, fit_angles
from analysis.physics.coulomb import predict


@dataclass
class Measured:
    """What the report is written from: `runs` (above), `per_cycle` run id -> per-cycle table,
    `analyses` run id -> {"full", "steady"} Analyses, the study's name and file, where its run
    folders are, the ids not finished, and the particle-steps of other studies to project."""

    runs: pd.DataFrame
    per_cycle: dict
    analyses: dict
    study_name: str
    study_file: str
    run_folders: str
    missing: list
    projections: dict = field(default_factory=dict)   # label -> (runs, particle-steps)
    results: str = ""   # the folder of the result files the runs were read from
    # phi (deg) of each seed of a calibration apart from the runs, by material (the runs' `material`
    # value; None: the base's), and the folder they were read from
    calibration_phi_deg: dict = field(default_factory=dict)
    # the same seeds' normalised forces, (P_passive_rel, P_active_rel) pairs by material alike
    calibration_forces: dict = field(default_factory=dict)
    # the core-seconds of the seeds that record theirs, by material alike
    calibration_core_s: dict = field(default_factory=dict)
    calibration_source: str = ""
    # material -> {"setting", "phi_w"} of each calibrated material, for those without runs
    calibration_settings: dict = field(default_factory=dict)
    # the base pile shaken in its box (the vibrated angle of repose), one row a run: seed,
    # beta_initial_deg, beta_steady_deg, speed (m per cycle); and their folder
    repose: pd.DataFrame | None = None
    repose_source: str = ""


@dataclass
class Context:
    """The ensembles the sections share."""

    runs: pd.DataFrame
    ref: pd.DataFrame        # at the sweep's largest stroke
    sweep: pd.DataFrame      # flat start, free surface, base material
    ref_flat: pd.DataFrame   # both
    materials: dict          # material (the runs' `material` value) -> calibration and theory
    per_cycle: dict
    analyses: dict
    repose: pd.DataFrame | None = None   # `Measured.repose`
    repose_source: str = ""
    probes: dict = field(default_factory=dict)   # `probes`: calibrated materials without runs

    @classmethod
    def of(cls, m: Measured) -> "Context":
        runs = m.runs
        ref, sweep = runs[runs["at_ref"]], runs[runs["sweep"]]
        materials = calibrate(ref, m.calibration_phi_deg, m.calibration_source, m.calibration_forces,
                              m.calibration_core_s)
        return cls(runs, ref, sweep, ref[ref["sweep"]], materials, m.per_cycle, m.analyses, m.repose,
                   m.repose_source, probes(m.calibration_phi_deg, m.calibration_settings, m.calibration_core_s,
                                           set(materials), m.calibration_source, m.calibration_forces))

    @property
    def base(self):
        return next((m for m in self.materials.values() if m["is_base"]), None)

    @property
    def theory(self):
        return self.base["theory"] if self.base else None


def _beta_cyclic_sd(phi, phi_w, phi_se, theory) -> float:
    """The standard uncertainty of beta_cyclic that the calibrated phi's standard error carries
    (phi_w is the contact wall friction, taken as exact: its own effect is stated apart)."""
    if theory is None or theory["cyclic_reason"] is not None or not np.isfinite(phi_se):
        return float("nan")
    try:
        return cyclic_uncertainty(phi, phi_w, [[phi_se ** 2, 0.0], [0.0, 0.0]])["beta_cyclic_deg_sd"]
    except ValueError:  # the interval reaches where no cyclic solution exists
        return float("nan")


def calibrate(ref: pd.DataFrame, calibration_phi_deg: dict | None = None, calibration_source: str = "",
              calibration_forces: dict | None = None, calibration_core_s: dict | None = None) -> dict:
    """Per material: phi from the first cycle of its flat, free runs at the reference stroke
    (mean, SE and the seeds' values; `runs`, and `starts` its free runs of every initial slope),
    phi_w the contact wall friction, Coulomb's prediction and the uncertainty of beta_cyclic
    propagated from phi's. Where a material has seeds of a
    calibration of its own (`calibration_phi_deg[material]`, the base's also under None; read from
    `calibration_source`), they replace the runs' first cycles: more seeds of the same measurement,
    made apart from the runs. `joint` is the joint fit of phi and phi_w to the same seeds' forces
    (`calibration_forces`, or the runs' first cycles; `analysis.physics.calibration.fit_angles`),
    None with fewer than 2 seeds. `seed_core_s` is the median core-seconds of a calibration seed
    (`calibration_core_s`: NaN where none records it), the cost of the seeds a plan asks for."""
    out, calibration, forces = {}, calibration_phi_deg or {}, calibration_forces or {}
    seed_costs = calibration_core_s or {}
    free = ref[ref["lid_kg"] == 0]
    every_start = dict(list(free.groupby("material", sort=False)))
    flat = free[free["initial_slope_deg"] == 0]
    for material, g in flat.groupby("material", sort=False):
        is_base = bool(g["base_material"].iloc[0])
        seeds = calibration.get(material, ()) + (calibration.get(None, ()) if is_base else ())
        own = len(seeds) > 0
        phi = pd.Series(seeds, dtype=float) if own else g["calib_phi_from_ratio_deg"].dropna()
        if own:
            pairs = forces.get(material, ()) + (forces.get(None, ()) if is_base else ())
        else:
            cols = [c for c in ("calib_P_passive_rel", "calib_P_active_rel") if c in g]
            pairs = list(g[cols].dropna().itertuples(index=False, name=None)) if len(cols) == 2 else []
        costs = seed_costs.get(material, ()) + (seed_costs.get(None, ()) if is_base else ())
        phi_w = float(g["wall_friction_deg"].iloc[0])
        measured = _seeds_measured(phi, pairs, costs)
        theory = predict(measured["phi"], phi_w) if 0 < measured["phi"] < 89 else None
        out[material] = {
            "is_base": is_base, "setting": g["setting"].iloc[0], **measured, "phi_w": phi_w,
            "runs": g, "starts": every_start[material], "theory": theory,
            "beta_cyclic_sd": _beta_cyclic_sd(measured["phi"], phi_w, measured["phi_err"], theory),
            "source": calibration_source if own else "the first cycle of these runs"}
    return out


def _seeds_measured(phi: pd.Series, pairs, costs) -> dict:
    """What a material's calibration seeds give, as `calibrate` and `probes` both hold it: phi's
    mean, SE and values (deg), the joint fit to the seeds' force pairs, a seed's median cost."""
    return {"phi": float(phi.mean()) if len(phi) else float("nan"), "phi_err": _sem(phi),
            "phi_values": phi.to_numpy(), "joint": _joint(pairs),
            "seed_core_s": float(np.median(costs)) if costs else float("nan")}


def probes(calibration_phi_deg: dict, settings: dict, calibration_core_s: dict, have_runs: set,
           source: str = "", calibration_forces: dict | None = None) -> dict:
    """The calibrated materials without runs of their own (a probe of a setting before its runs
    are paid for): material -> {"setting", "phi" (mean, deg), "phi_err" (SE), "phi_values",
    "phi_w" (the contact wall friction, deg), "seed_core_s" (median), "source", "joint" (`_joint`
    of its seeds' forces)}, for each material of `calibration_phi_deg` that `settings` names and
    `have_runs` does not hold."""
    out = {}
    for material, values in calibration_phi_deg.items():
        if material is None or material in have_runs or material not in settings:
            continue
        out[material] = {"is_base": False, **settings[material], "source": source,
                         **_seeds_measured(pd.Series(values, dtype=float).dropna(),
                                           (calibration_forces or {}).get(material, ()),
                                           (calibration_core_s or {}).get(material, ()))}
    return out


def _joint(pairs) -> dict | None:
    """`fit_angles` over (P_passive_rel, P_active_rel) pairs; None with fewer than 2 or no spread."""
    if len(pairs) < 2:
        return None
    p_passive, p_active = zip(*pairs)
    try:
        return fit_angles(p_passive, p_active)
    except ValueError:
        return None


def _starts(ctx: Context) -> pd.DataFrame:
    ref = ctx.ref
    return ref[ref["base_material"] & (ref["lid_kg"] == 0)]


def _slopes(ctx: Context, runs: pd.DataFrame) -> pd.DataFrame:
    """The slope per cycle (index cycle) of each run (a column per run id)."""
    return pd.DataFrame({rid: ctx.per_cycle[rid]["beta_deg"] for rid in runs["run_id"]})


def _core_s(runs: pd.DataFrame) -> pd.Series:
    """Core-seconds per run over all its attempts (`core_s`), the last attempt's wall time for
    runs measured without it."""
    wall = pd.to_numeric(runs["wall_s"], errors="coerce")
    if "core_s" not in runs:
        return wall
    return pd.to_numeric(runs["core_s"], errors="coerce").fillna(wall)


def _sem(values) -> float:
    v = pd.Series(values, dtype=float).dropna()
    return float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
