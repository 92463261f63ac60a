"""Reproduce the paper: run a reproduction study (liggghts_driver/flows/studies/<scale>.toml) on Dask and write
a report (Markdown and figures) that compares the simulations with the Coulomb theory and
answers the paper's open questions with error bars.

The study's runs are sorted into ensembles by what they change (stroke, initial slope, lid,
material); seeds make the ensembles. The stroke sweep is the flat-start, free-surface runs of
the base material; the other comparisons are made at the sweep's largest stroke.
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.reports.context import Measured
from analysis.reports.records import MEASURE_VERSION, from_record, measured_record
from analysis.reports.reproduction import write_report

from ..derived import derive
from ..runfolder import hdf5_path
from ..scene import Model
from ..study import (DEFAULT_ROOT, Study, load_study, results_dir, run_study, selected, study_records,
                     update_records)
from ..study.results import RESULTS_DIR, core_s_all_attempts
from .box import wedge_check
from .postprocess import after_run
from .steady import run_as_asked

SCALES = ("small", "campaign", "paper")
# A run restarted from another run's settled pile (the study's packing cache) starts without the
# contacts' tangential history. A test with 4 seeds resolved no effect of it (docs/speed-vs-error.md),
# but ensembles compared here should not differ by how their piles were made: every run settles
# its own pile, for about 3% more steps.
PACKING_CACHE = False
STUDY_DIR = Path(__file__).resolve().parent / "studies"  # package data


def study_file(scale: str) -> Path:
    return STUDY_DIR / f"{scale}.toml"


def report_path(study: Study) -> Path:
    """Where a study's report goes unless told: its study file's `report`, else docs/<name>.md."""
    return Path(study.report) if study.report else Path("docs") / f"{study.name}.md"


def reproduce(study: Study, root=DEFAULT_ROOT, report: Path | None = None, *, scheduler=None,
              run: bool = True, progress=None, only=None) -> Path:
    """Run the study's missing runs (unless run=False; `only`: those that the KEY=VALUE selections
    of `liggghts_driver.study.selected` keep), measure the finished ones and write the report (default
    `report_path(study)`, its figures in figures/<its stem>/ beside it); return its path."""
    if run:
        run_study(selected(study, only), root, scheduler=scheduler, reuse_packing=PACKING_CACHE, after=after_run,
                  progress=progress, runner=run_as_asked)
    report = Path(report) if report is not None else report_path(study)
    write_report(collect(study, root), report)
    return report


def _material(scene) -> tuple:
    """What makes a run's material its own: contact, wall and rolling friction, a rough face, and
    the grains' model and shape (kind, cylinder length, turned fraction), so that the calibration
    seeds of cylinders are never pooled with those of discs of the same friction."""
    return material_of(scene.to_dict())


def material_of(scene: dict) -> tuple:
    """`_material` of a scene as a dict (a result file's `scene`)."""
    m, b, g = scene["material"], scene["bulldozer"], scene.get("grains", {})
    return (m["friction_deg"], m["wall_friction_deg"], m["rolling_friction"], b["rough_face"],
            scene.get("model", {}).get("kind", Model.kind), g.get("length_m"), g.get("turned_fraction", 0.0))


def roles(study: Study) -> pd.DataFrame:
    """What each run of the study varies: stroke, initial slope, lid mass, material, seed."""
    rows = []
    for r in study.runs:
        s = r.scene
        rows.append({"run_id": r.id, "amplitude_m": s.bulldozer.amplitude_m,
                     "initial_slope_deg": s.geometry.initial_slope_deg,
                     "lid_kg": s.lid.mass_kg if s.lid is not None else 0.0,
                     "material": _material(s), "seed": s.model.seed,
                     "friction_deg": s.material.friction_deg,
                     "wall_friction_deg": s.material.wall_friction_deg,
                     "rolling_friction": s.material.rolling_friction, "rough_face": s.bulldozer.rough_face,
                     "drive": s.bulldozer.drive, "period_s": s.bulldozer.period_s,
                     "cycles": s.bulldozer.cycles, "h0_nominal_m": s.geometry.height_m,
                     "length_m": s.geometry.length_m, "wedge_needs_m": _wedge_needs(s), **_model(s)})
    table = pd.DataFrame(rows)
    base = Counter(table["material"]).most_common(1)[0][0]
    table["base_material"] = [m == base for m in table["material"]]
    flat_free = (table["base_material"] & (table["initial_slope_deg"] == 0) & (table["lid_kg"] == 0)
                 & (table["drive"] == "wall"))
    table["sweep"] = flat_free
    ref = table.loc[flat_free, "amplitude_m"].max() if flat_free.any() else table["amplitude_m"].max()
    table["at_ref"] = np.isclose(table["amplitude_m"], ref)
    table["setting"] = [_label(r) for r in table.itertuples()]
    return table


def _label(r) -> str:
    parts = [f"x0 = {r.amplitude_m * 1e3:g} mm"]
    if r.initial_slope_deg:
        parts.append(f"start {r.initial_slope_deg:g} deg")
    if r.lid_kg:
        parts.append(f"lid {r.lid_kg * 1e3:g} g")
    if r.drive == "box":
        parts.append("the box shaken, the wall at rest in it")
    if not r.base_material:
        parts.append(_material_words(r.material))
    return ", ".join(parts)


def _material_words(material: tuple) -> str:
    """A material (`material_of`) in words: its grains where they are not the in-plane discs, then
    contact, rolling and wall friction and a rough face."""
    friction, wall, rolling, rough, kind, length_m, turned = material
    grains = ""
    if kind != Model.kind:
        grains = kind + (f" of L = {length_m * 1e3:g} mm" if length_m is not None else "")
        grains += (f", {turned:.0%} turned" if turned else "") + ", "
    return (grains + f"contact friction {friction:g} deg, rolling {rolling:g}, wall friction {wall:g} deg"
            + (", rough face" if rough else ""))


def _wedge_needs(scene) -> float:
    """The box length (m) the cyclic Coulomb wedge needs at the scene's stated bulk friction and
    stroke (`flows.box.wedge_check`); NaN without a bulk friction or a cyclic solution."""
    check = wedge_check(scene)
    return float("nan") if check is None or check.length_needed_m is None else float(check.length_needed_m)


def _model(scene) -> dict:
    """The model and numerics of a scene as text, and its estimated particle-steps."""
    d = derive(scene)
    return {"model": f"{scene.model.kind}, E = {derive(scene).youngs_modulus_pa:.2g} Pa, "
                     f"dt = {d.rayleigh_fraction:.2f} t_Rayleigh, T = {scene.bulldozer.period_s:g} s",
            "particle_steps_estimate": d.particle_steps_estimate}


def collect(study: Study, root=DEFAULT_ROOT):
    """The `analysis.reports.context.Measured` the report is written from, read from the
    study's result files alone (`<root>/results/<study>/<run id>.json`). A finished run folder
    whose record is missing or out of date is measured first
    (`analysis.reports.records.measured_record`) and its record written, so the records grow
    with the runs and the report can be rewritten where the run folders are gone."""
    table = roles(study)
    update_records(study, root, measure=lambda folder: measured_record(hdf5_path(folder)), version=MEASURE_VERSION)
    records, missing = study_records(study, root)
    rows, per_cycle, analyses = [], {}, {}
    for run_id, rec in records.items():
        if "measured" not in rec:
            missing.append(run_id)
            continue
        row, cycles, res = from_record(rec["measured"])
        rows.append({"run_id": run_id, **row, "core_s": core_s_all_attempts(rec)})
        per_cycle[run_id], analyses[run_id] = cycles, res
    measured = table.merge(pd.DataFrame(rows), on="run_id", how="inner") if rows else table.iloc[:0]
    projections = {"This study": (len(table), float(table["particle_steps_estimate"].sum()))}
    for scale in SCALES:
        path = study_file(scale)
        if path.is_file() and path.resolve() != Path(study.path).resolve():
            other = roles(load_study(path))
            projections[f"The `{scale}` study (`{_display(path)}`)"] = (
                len(other), float(other["particle_steps_estimate"].sum()))
    phi, forces, seed_core_s, source, settings = calibration_phi(study, root)
    repose, repose_source = repose_runs(study, root)
    return Measured(measured, per_cycle, analyses, study.name, _display(study.path),
                    _display(study.directory(root)), missing, projections,
                    results=_display(results_dir(study, root)), calibration_phi_deg=phi,
                    calibration_forces=forces, calibration_core_s=seed_core_s, calibration_source=source,
                    calibration_settings=settings,
                    repose=repose, repose_source=repose_source)


def calibration_phi(study: Study, root=DEFAULT_ROOT) -> tuple[dict, dict, dict, str, dict]:
    """phi (deg) of each seed of the study's own calibrations (`calibration` in the study file:
    `<root>/results/<name>/seeds-*.json`, written by `embankment calibrate --json`) by the material
    they calibrate (`material_of` their `scene`; None for a file without one: the base pile's); the
    seeds' forces (P_passive_rel, P_active_rel) by material alike, for the joint fit of phi and
    phi_w; the core-seconds of the seeds that record theirs, by material alike; where they were
    read from; and each named material's setting as the report names one without runs of its own
    ({"setting": its stroke and `_material_words`, "phi_w": its contact wall friction (deg),
    "seed_cycle_core_s": the median core-seconds of its seeds' one cycle, NaN where none records it}).
    ({}, {}, {}, "", {}) for a study without one."""
    if study.calibration is None:
        return {}, {}, {}, "", {}
    folder = Path(root) / RESULTS_DIR / study.calibration
    files = sorted(folder.glob("seeds-*.json"))
    if not files:
        raise FileNotFoundError(f"study {study.name}: calibration = {study.calibration!r} names {folder}, "
                                "which holds no seeds-*.json (embankment calibrate ... --json)")
    phi: dict = {}
    forces: dict = {}
    core_s: dict = {}
    settings: dict = {}
    cycle_core_s: dict = {}
    for f in files:
        data = json.loads(f.read_text())
        key = material_of(data["scene"]) if "scene" in data else None
        if key is not None:
            stroke = data["scene"]["bulldozer"].get("amplitude_m")
            settings[key] = {"setting": (f"x0 = {stroke * 1e3:g} mm, " if stroke else "") + _material_words(key),
                             "phi_w": float(data["scene"]["material"]["wall_friction_deg"])}
        phi[key] = phi.get(key, ()) + tuple(float(r["phi_from_ratio_deg"]) for r in data["runs"]
                                            if r.get("phi_from_ratio_deg") is not None)
        forces[key] = forces.get(key, ()) + tuple((float(r["P_passive_rel"]), float(r["P_active_rel"]))
                                                  for r in data["runs"]
                                                  if r.get("P_passive_rel") is not None and r.get("P_active_rel") is not None)
        core_s[key] = core_s.get(key, ()) + tuple(float(r["core_s"]) for r in data["runs"] if r.get("core_s") is not None)
        cycle_core_s[key] = cycle_core_s.get(key, ()) + tuple(float(r["cycle_core_s"]) for r in data["runs"]
                                                              if r.get("cycle_core_s") is not None)
    for key, setting in settings.items():
        costs = cycle_core_s.get(key, ())
        setting["seed_cycle_core_s"] = float(np.median(costs)) if costs else float("nan")
    return phi, forces, core_s, _display(folder), settings


REPOSE_COLUMNS = ("seed", "material", "amplitude_m", "period_s", "beta_initial_deg", "beta_steady_deg", "speed")


def repose_runs(study: Study, root=DEFAULT_ROOT) -> tuple[pd.DataFrame | None, str]:
    """The measured runs of the study's shaken-box study (`repose` in the study file:
    `<root>/results/<name>/*.json`, records measured by `embankment reproduce` of that study), one
    row each: seed, material (`material_of` its scene: the report compares each regime's starts with
    its own pile's), the box's stroke (m) and period (s), slope after settling and steady slope
    (deg), convection speed (m per cycle); and where they were read from. (None, "") for a study
    without one."""
    if study.repose is None:
        return None, ""
    folder = Path(root) / RESULTS_DIR / study.repose
    rows = []
    for path in sorted(folder.glob("*.json")):
        rec = json.loads(path.read_text())
        if rec.get("scene", {}).get("bulldozer", {}).get("drive") != "box" or "measured" not in rec:
            continue
        row, _, _ = from_record(rec["measured"])
        if np.isfinite(row.get("beta_steady_deg", np.nan)):
            drive = rec["scene"]["bulldozer"]
            rows.append({"seed": rec["scene"].get("model", {}).get("seed"),
                         "material": material_of(rec["scene"]) if "material" in rec["scene"] else None,
                         "amplitude_m": float(drive.get("amplitude_m", np.nan)),
                         "period_s": float(drive.get("period_s", np.nan)),
                         **{k: float(row.get(k, np.nan)) for k in REPOSE_COLUMNS[4:]}})
    if not rows:
        raise FileNotFoundError(f"study {study.name}: repose = {study.repose!r} names {folder}, which holds no "
                                "measured run with bulldozer.drive = box (embankment reproduce --study ... of it)")
    return pd.DataFrame(rows, columns=list(REPOSE_COLUMNS)), _display(folder)


def _display(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
