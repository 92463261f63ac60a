"""Calibration: the macroscopic phi and phi_w of a scene's packing, and the contact parameter
that gives a requested phi.

Each measurement is an ensemble of one-cycle runs differing only by their seed (single runs of a
small pile scatter by 10-30%): the angles are reported as mean, standard error and Student-t
95% half-width with the number of seeds measured (a seed whose run failed, or whose forces no
wedge fits, is listed under `failed` and left out). The seeds run as a study (`seed_study`) on the
study engine's Dask cluster: side by side on this machine's cores, or on SLURM or PBS jobs.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis.io.h5md import load
from analysis.errors import AnalysisError
from analysis.physics.calibration import fit_angles, measure
from analysis.physics.statistics import t_interval

from ..errors import EmbankmentError
from ..runfolder import read_manifest
from ..scene import Scene, apply_overrides, scene_from_dict
from ..study import ClusterSpec, Study, StudyRun, run_study, write_summary
from ..study.results import core_s_all_attempts
from .postprocess import ingest_folder


def _variant(scene: Scene, **overrides) -> Scene:
    data = apply_overrides(scene.to_dict(), {"bulldozer.cycles": 1, **overrides})
    data.pop("lid", None)  # the wedge theory is for a free surface
    return scene_from_dict(data)


def seed_study(scene: Scene, out_dir: Path, seeds: int, cluster: ClusterSpec = ClusterSpec()) -> Study:
    """The one-cycle realisations of `scene` at `seeds` consecutive seeds from its own, as a study
    whose run folders are `out_dir`/seed<k> (so that calls with disjoint seeds add to one folder,
    and a call again goes on from the seeds already run). It keeps no result files: the
    calibration's own output (`measure_angles`) is its record."""
    return _seeds(scene, out_dir, [scene.model.seed + k for k in range(seeds)], cluster)


def _seeds(scene: Scene, out_dir: Path, numbers, cluster: ClusterSpec) -> Study:
    out_dir = Path(out_dir)
    variants = [_variant(scene, **{"model.seed": k}) for k in numbers]
    runs = tuple(StudyRun(f"seed{s.model.seed}", {"model.seed": s.model.seed}, s) for s in variants)
    # no study file: the folder stands for it in the summary's provenance
    return Study(name=out_dir.name, path=out_dir, base=out_dir, runs=runs, cluster=cluster, records=False)


def _folder_study(scene: Scene, out_dir: Path, study: Study) -> Study:
    """`study` with every other seed<k> folder of `out_dir` (those other calls ran), so that the
    folder's summary lists them all, not only the last call's seeds."""
    asked = {r.scene.model.seed for r in study.runs}
    found = {int(p.name[4:]) for p in Path(out_dir).glob("seed*") if p.name[4:].isdigit() and p.is_dir()}
    return _seeds(scene, out_dir, sorted(asked | found), study.cluster)


def measure_angles(scene: Scene, out_dir: Path, seeds: int = 3, progress: bool | None = False,
                   cluster: ClusterSpec = ClusterSpec(), scheduler: str | None = None) -> dict:
    """Run `seeds` one-cycle realisations of `scene` (`seed_study`, on `cluster` or the running
    Dask `scheduler`) and measure their macroscopic angles."""
    study = seed_study(scene, out_dir, seeds, cluster)
    run_study(study, Path(out_dir).parent, scheduler=scheduler, progress=progress)
    write_summary(_folder_study(scene, out_dir, study), Path(out_dir).parent)
    rows, failed = [], []
    for run in study.runs:
        folder = Path(out_dir) / run.id
        manifest = read_manifest(folder) or {}
        why = None
        if manifest.get("status") != "done":
            why = f"run {manifest.get('status', 'not started')}: {manifest.get('reason') or 'no reason recorded'}"
        else:
            try:
                # each seed's core-seconds (every attempt) cost the seeds a report asks for, its
                # cycle's (the last attempt's) what a longer run of the same pile adds per cycle
                rows.append({**measure(load(ingest_folder(folder))), "core_s": core_s_all_attempts(manifest),
                             "cycle_core_s": _cycle_core_s(manifest)})
            except (AnalysisError, ValueError) as exc:  # e.g. a force ratio no wedge gives: keep the others
                why = str(exc)
        if why is not None:
            failed.append({"seed": run.scene.model.seed, "folder": str(folder), "reason": why})
    if not rows:
        raise EmbankmentError(f"no seed of {seeds} could be measured: {failed[0]['reason']}")
    # the scene (its first seed's) says which pile this calibrates, for a report that holds several
    out = {"runs": rows, "seeds": seeds, "n": len(rows), "failed": failed, "scene": _variant(scene).to_dict()}
    for key in ("phi_from_ratio_deg", "phi_deg", "phi_w_deg", "ratio", "P_passive_rel", "P_active_rel"):
        values = np.array([r[key] for r in rows if r.get(key) is not None], float)
        values = values[np.isfinite(values)]
        ci = t_interval(values) if len(values) else None
        out[key] = ci.mean if ci else None
        out[key + "_err"] = ci.sd / math.sqrt(ci.n) if ci and ci.n > 1 else None  # standard error
        out[key + "_ci95"] = ci.half_width if ci else None  # Student-t 95% half-width, n - 1 dof
        out[key + "_n"] = ci.n if ci else 0
    # phi and phi_w fitted together to the ensemble's two force levels, with their covariance
    out["joint"] = fit_angles([r["P_passive_rel"] for r in rows], [r["P_active_rel"] for r in rows])
    return out


def find_rolling_friction(scene: Scene, target_phi_deg: float, out_dir: Path, seeds: int = 3,
                          bounds: tuple[float, float] = (0.0, 0.3), tol_deg: float = 1.0,
                          max_iter: int = 8, progress: bool | None = False, cluster: ClusterSpec = ClusterSpec(),
                          scheduler: str | None = None) -> dict:
    """Bisect the rolling friction coefficient until the measured phi (from the force ratio,
    at the scene's wall friction) is within `tol_deg` of the target, or its error bar covers it."""
    lo, hi = bounds
    history = []

    def phi_at(mu_r):
        m = measure_angles(_variant(scene, **{"material.rolling_friction": mu_r}),
                           Path(out_dir) / f"rolling{mu_r:.4f}", seeds, progress, cluster, scheduler)
        history.append({"rolling_friction": mu_r, "phi_deg": m["phi_from_ratio_deg"],
                        "phi_err_deg": m["phi_from_ratio_deg_err"]})
        return m["phi_from_ratio_deg"], m["phi_from_ratio_deg_err"] or 0.0

    phi_lo, _ = phi_at(lo)
    phi_hi, _ = phi_at(hi)
    if not phi_lo <= target_phi_deg <= phi_hi:
        return {"found": False, "history": history,
                "reason": f"phi {target_phi_deg} deg is outside [{phi_lo:.1f}, {phi_hi:.1f}] reached by "
                          f"rolling friction {lo}..{hi}"}
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        phi, err = phi_at(mid)
        if abs(phi - target_phi_deg) <= max(tol_deg, err):
            return {"found": True, "rolling_friction": mid, "phi_deg": phi, "phi_err_deg": err, "history": history}
        lo, hi = (mid, hi) if phi < target_phi_deg else (lo, mid)
    return {"found": False, "history": history, "reason": f"no convergence in {max_iter} steps"}


def _cycle_core_s(manifest: dict) -> float | None:
    """Core-seconds of a one-cycle seed's cyclic stage (LIGGGHTS' loop time times its ranks), None
    where the manifest does not split its loop time by stage."""
    cycles = (manifest.get("liggghts_loop_s_by_stage") or {}).get("cycles")
    return round(cycles * (manifest.get("np") or 1), 3) if cycles is not None else None
