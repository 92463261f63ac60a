"""The whole analysis of one run, from its HDF5 file: mean flow, diffusion about it, free surface,
failure angles and wall force, stored under /analysis (`analysis.io.store`) and summarised as
JSON-ready metrics (`analysis.metrics`).

    metrics = analyze("runs/demo/demo.h5")
    metrics = analyze("bare.h5", frames_per_cycle=2, figures_dir="figs")

`compute(run, ...)` does the numbers on a loaded `Run` without touching any file;
`analysis.io.store.write_analysis` stores them; `read_analysis` reads them back. Units are SI; displacements are
per cycle (the mean field) or per half cycle (the push and pull fields). docs/analysis.md says
what every quantity is and how it is computed.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
from scipy.constants import g as GRAVITY_M_S2
from scipy.spatial import cKDTree

from .errors import AnalysisError
from .io.h5md import Run, cycle_phase, load
from .io.store import write_analysis
from .metrics import metrics as run_metrics
from .physics import coulomb
from .physics.convection import (
    HALVES,
    flowing_cells,
    MeanField,
    X,
    Z,
    cell_index,
    cycle_displacements,
    default_bin_size,
    divergence,
    grid_edges,
    half_cycle_displacements,
    mean_field,
    nearest_grains,
    stream_function,
    tracks,
)
from .physics.coulomb import predict
from .physics.inertial import band_inertial_numbers
from .physics.packing import psi6_mean
from .physics.diffusion import accumulated_paths, diffusion_coefficients, ensemble_msd, \
    fluctuations, msd_per_grain
from .physics.surface import failure_angles, shear_band_angles, surface_profiles, surface_slope
from .physics.wallforce import force_per_cycle, force_unit_N
from .stress_stage import CELL_DIAMETERS, WIDTH_DIAMETERS, StressMaps, stress_maps

MIN_COUNT = 5                # samples a cell of the mean field needs (else NaN)
PACKING_FRAMES = 12          # frames whose hexatic order is measured (freud: ~0.1-0.2 s per 2000 grains)
MAX_LAG_CYCLES = 20
LAYER_DIAMETERS = 3.0        # thickness of the wall and surface regions
# the diffusion grid is coarsened (up to MAX_COARSEN times the field's cells) until the median
# cell holds this many samples per cycle of lag: the bias of D, ~3 max_lag / samples per cell,
# then stays near 10 % or below
SAMPLES_PER_LAG = 30
MAX_COARSEN = 4
# where the tracked grains start: (distance from the wall, height), in pile heights h0
TRACK_POINTS_H0 = ((0.25, 0.5), (0.6, 0.7), (1.0, 0.85), (0.15, 0.15), (2.0, 0.4))
REGIONS = ("wall", "surface", "bulk")
MOTION_REGIONS = ("flowing", "static")   # by the mean flow at a grain's mean position (`_flowing`)
WALL_BINS_DIAMETERS = 3.0    # the pile height at the wall: surface bins this close to its face


@dataclass
class Analysis:
    """Everything `compute` finds, in memory; arrays and tables in SI units.

    field: mean displacement per cycle (MeanField), psi its stream function (m^2/cycle),
    div its divergence (1/cycle); push, pull: mean displacement per half cycle on the same grid
    (None with an odd number of frames per cycle). tracks: `convection.tracks` of the chosen
    grains. msd: ensemble MSD (columns msd_xx, msd_zz, m^2) indexed by (region, lag_cycles),
    region "all" for every grain, "wall", "surface", "bulk" by position and "flowing", "static"
    by the mean flow where the grain is (`_flowing`); D: diffusion coefficients per region (`diffusion_coefficients`
    plus intercept_xx, intercept_zz in m^2). region: region of each grain (None if incomplete).
    surface: `surface_slope` table plus wall_x_m and h_wall_m (measured height at the wall);
    surface_x, surface_h: profiles h(x) per frame (m). failure: `failure_angles` table (None
    without a wall position). force: `force_per_cycle` table plus h_wall_m and force_unit_N (None
    without a force series). wall_x: wall face per frame (m), None if nothing says.
    stress: the coarse-grained stress of the frames with contacts (`stress_stage.StressMaps`),
    None when the file has no contacts. band_inertial: `inertial.band_inertial_numbers` of the
    shear band's grains per half cycle, grain indices those of the run (None without a wall
    position, half cycles, grain density or bulk density).
    """

    path: Path | None
    frames_per_cycle: int
    n_cycles: int
    positions_last: np.ndarray
    radius: np.ndarray
    wall_x: np.ndarray | None
    field: MeanField
    psi: np.ndarray
    div: np.ndarray
    push: MeanField | None
    pull: MeanField | None
    tracks: pd.DataFrame
    msd: pd.DataFrame | None
    D: pd.DataFrame | None
    region: np.ndarray
    surface: pd.DataFrame
    surface_x: np.ndarray
    surface_h: np.ndarray
    failure: pd.DataFrame | None
    force: pd.DataFrame | None
    theory: dict | None
    metrics: dict = field(default_factory=dict)
    stress: StressMaps | None = None
    packing: pd.DataFrame | None = None  # set by compute: `_packing_order`
    band_inertial: pd.DataFrame | None = None


# ---------------------------------------------------------------------------------------------
# entry point

def analyze(path, frames_per_cycle=None, figures_dir=None, bin_size_m=None, *, max_lag=None,
            slope_window_m=None, layer_m=None, stress_cell_diameters=CELL_DIAMETERS,
            stress_width_diameters=WIDTH_DIAMETERS) -> dict:
    """Analyse an HDF5 run file; store /analysis with it; return the metrics.

    Parameters
    ----------
    path : the .h5 file `ingest` wrote
    frames_per_cycle : frames per cycle, frame 0 at phase 0; required for a file that does not
        say (option --frames-per-cycle); must agree with the file when it does
    figures_dir : write the PNG figures there (analysis.views.figures)
    bin_size_m : grid spacing of the mean field, m (default 2.5 median grain diameters)
    max_lag : largest MSD lag in cycles (default min(20, cycles // 2), at least 2)
    slope_window_m : (near, far) distances from the wall face of the surface-slope fit, m
        (default 2 diameters to 2 diameters + h0)
    layer_m : thickness of the wall and surface regions of the diffusion, m (default 3 diameters)
    stress_cell_diameters, stress_width_diameters : cell size and kernel width (standard
        deviation) of the coarse-grained stress, in median grain diameters (files with contacts)

    Returns
    -------
    dict, JSON-ready (NaN as None), its keys listed in docs/analysis.md; also stored as the
    /analysis attribute `metrics_json`.
    """
    h5 = Path(path)
    if not h5.is_file():
        raise AnalysisError(f"{h5}: no such HDF5 file")
    if not h5py.is_hdf5(h5):
        raise AnalysisError(f"{h5}: not an HDF5 file; give the .h5 file that `embankment ingest` "
                            "wrote")
    try:
        run = load(h5)
    except (OSError, KeyError) as exc:
        raise AnalysisError(f"{h5}: not a readable run file ({exc})") from None
    except ValueError as exc:
        raise AnalysisError(str(exc)) from None
    result = compute(run, frames_per_cycle, bin_size_m=bin_size_m, max_lag=max_lag,
                     slope_window_m=slope_window_m, layer_m=layer_m,
                     stress_cell_diameters=stress_cell_diameters,
                     stress_width_diameters=stress_width_diameters)
    if figures_dir is not None:
        from .views.figures import write_figures  # matplotlib only when figures are asked for

        result.metrics["figures"] = [str(p) for p in write_figures(result, figures_dir)]
    write_analysis(h5, result)
    return result.metrics


# ---------------------------------------------------------------------------------------------
# the numbers

def compute(run: Run, frames_per_cycle=None, *, bin_size_m=None, max_lag=None,
            slope_window_m=None, layer_m=None, stress_cell_diameters=CELL_DIAMETERS,
            stress_width_diameters=WIDTH_DIAMETERS) -> Analysis:
    """All of the analysis of a loaded run; see `analyze` for the parameters."""
    k = _frames_per_cycle(run, frames_per_cycle)
    positions = np.asarray(run.positions, float)
    n_frames = len(positions)
    n_cycles = (n_frames - 1) // k
    if n_cycles < 1:
        raise AnalysisError(f"{run.path}: {n_frames} frames hold no whole cycle of "
                            f"{k} frames; at least {k + 1} are needed")
    _check_even_steps(run)
    radius = _radius(run)
    diameter = 2.0 * float(np.nanmedian(radius))
    scene, manifest = run.scene or {}, run.manifest or {}
    complete = np.isfinite(positions).all(axis=(0, 2))
    if not complete.any():
        raise AnalysisError(f"{run.path}: no grain is present in every frame")
    metrics_warnings = []
    status = manifest.get("status")
    if status in ("failed", "interrupted"):
        metrics_warnings.append(f"the run's manifest says status {status!r}: the frames may stop "
                                "before the scene's last cycle")
    if not complete.all():
        metrics_warnings.append(f"{(~complete).sum()} grains are missing from some frames and "
                                "left out of the tracks, diffusion and failure angles")

    # mean flow
    bin_size = float(bin_size_m) if bin_size_m is not None else default_bin_size(radius)
    if not bin_size > 0:
        raise AnalysisError(f"bin_size_m = {bin_size_m!r}: must be > 0", option="bin_size_m")
    # the extreme positions stand for all of them in grid_edges (one pass over the frames)
    extent = np.array([np.nanmin(positions, axis=(0, 1)), np.nanmax(positions, axis=(0, 1))])
    x_edges, z_edges = grid_edges(extent, bin_size)
    start, step = cycle_displacements(positions, k)
    fld = mean_field(start, step, x_edges, z_edges, min_count=MIN_COUNT)
    psi, div = stream_function(fld), divergence(fld)
    push = pull = None
    if k % 2 == 0:
        push, pull = (mean_field(*half_cycle_displacements(positions, k, half), x_edges,
                                 z_edges, min_count=MIN_COUNT) for half in HALVES)

    # free surface
    wall_x, wall_source = _wall_positions(run, scene, k)
    surf_edges = grid_edges(extent, diameter)[0]
    surface_x = 0.5 * (surf_edges[1:] + surf_edges[:-1])
    surface_h = surface_profiles(positions, radius, surf_edges)
    h0_nominal = ((scene.get("geometry") or {}).get("height_m")
                  or _height_near_wall(surface_x, surface_h[0], diameter))
    window = tuple(slope_window_m) if slope_window_m is not None \
        else (2 * diameter, 2 * diameter + h0_nominal)
    wall_or_zero = wall_x if wall_x is not None else np.zeros(n_frames)
    surface = surface_slope(surface_x, surface_h, wall_or_zero, window, k)
    surface["wall_x_m"] = wall_or_zero
    surface["h_wall_m"] = _height_at_wall(surface_x, surface_h, wall_or_zero, diameter)
    if wall_x is None:
        metrics_warnings.append("no wall position (scene or force series): the surface slope is "
                                "fitted from x = 0 and the failure angles are left out")

    # failure angles
    failure = None
    if wall_x is not None and k % 2 == 0:
        failure = failure_angles(positions[:, complete], wall_x, k)
        band = shear_band_angles(positions[:, complete], wall_x, k, bin_m=bin_size,
                                 reach_m=h0_nominal)
        failure["alpha_strain_deg"] = band["alpha_strain_deg"].to_numpy()  # same half cycles, same order

    # tracks of a few grains, chosen near fixed points of the pile at the first frame
    chosen = _track_grains(positions[0], complete, h0_nominal, wall_or_zero[0])
    track_table = tracks(positions, chosen, k)
    if run.ids is not None:
        track_table["id"] = np.asarray(run.ids)[track_table["grain"]]

    # diffusion about the local mean flow
    layer = float(layer_m) if layer_m is not None else LAYER_DIAMETERS * diameter
    region = _regions(positions[::k], complete, surface_x, surface_h[::k], layer)
    motion = _flowing(positions[::k], complete, fld)
    msd = D = None
    lags = _max_lag(n_cycles, max_lag)
    diffusion_info = {"D_max_lag_cycles": lags}
    if lags is None:
        metrics_warnings.append(f"{n_cycles} cycles are too few for a diffusion coefficient "
                                "(at least 3 are needed)")
    else:
        try:
            msd, D, diffusion_info = _diffusion(start[:, complete], step[:, complete],
                                                extent, bin_size, lags, region[complete], motion[complete])
        except ValueError as exc:  # too few samples per cell for the local mean-flow fit
            metrics_warnings.append(f"no diffusion coefficient: {exc}")

    # wall force
    force = None
    rho_bulk, packing = _bulk_density(positions[0], radius, scene, surface_x, surface_h[0],
                                      wall_or_zero[0], diameter)
    packing_last = _bulk_density(positions[-1], radius, scene, surface_x, surface_h[-1],
                                 wall_or_zero[-1], diameter)[1]
    thickness = ((manifest.get("derived") or {}).get("thickness_m")
                 or (scene.get("grains") or {}).get("length_m")
                 or (scene.get("grains") or {}).get("diameter_m"))
    h0_cycle = surface.groupby("cycle")["h_wall_m"].mean()
    series = _force_series(run, k)
    if series is not None:
        density = rho_bulk if rho_bulk is not None else np.nan
        layer_thickness = thickness if thickness is not None else np.nan
        force = force_per_cycle(series, density, h0_cycle, layer_thickness)
        force["h_wall_m"] = h0_cycle.reindex(force.index)
        force["force_unit_N"] = force_unit_N(density, force["h_wall_m"], layer_thickness)
    else:
        metrics_warnings.append("no wall force series (P_N) in the file")

    theory = _theory(scene)

    # inertial number in the shear band
    band_inertial = None
    grain_density = (scene.get("grains") or {}).get("density_kg_m3")
    if failure is not None and grain_density is not None and rho_bulk is not None:
        time = np.asarray(run.time, float)
        period = (scene.get("bulldozer") or {}).get("period_s")
        if not np.isfinite(time).all() and period:  # a dump without its timestep
            time = np.arange(n_frames) * float(period) / k
        band_inertial = band_inertial_numbers(
            positions[:, complete], radius[complete], wall_x, time, k,
            grain_density_kg_m3=grain_density, bulk_density_kg_m3=rho_bulk, surface_x_m=surface_x,
            surface_h_m=surface_h, overload_Pa=_lid_load_Pa(scene, thickness), bin_m=bin_size,
            reach_m=h0_nominal)
        band_inertial["grain"] = np.flatnonzero(complete)[band_inertial["grain"].to_numpy(int)]
    elif failure is not None:
        metrics_warnings.append("no grain or bulk density: no measured inertial number")

    # coarse-grained stress, where the file has contacts
    stress = None
    if run.has_contacts:
        if thickness is None:
            metrics_warnings.append("no layer thickness in the manifest or scene: no stress fields")
        else:
            last = n_frames - 1
            pushed = [f for f in range(n_frames) if k % 2 == 0 and f % k == k // 2]
            stress = stress_maps(
                run, diameter_m=diameter, thickness_m=float(thickness),
                grain_density_kg_m3=(scene.get("grains") or {}).get("density_kg_m3"),
                bulk_density_kg_m3=rho_bulk, wall_x=wall_or_zero, surface_x=surface_x,
                surface_h0=surface_h[0], far_wall_x_m=(scene.get("geometry") or {}).get("length_m"),
                phi_deg=(scene.get("material") or {}).get("bulk_friction_deg"),
                chain_frames={last - last % k, *pushed[-1:]},
                cell_diameters=stress_cell_diameters, width_diameters=stress_width_diameters)
    result = Analysis(
        path=run.path, frames_per_cycle=k, n_cycles=n_cycles, positions_last=positions[-1],
        radius=radius, wall_x=wall_x, field=fld, psi=psi, div=div, push=push, pull=pull,
        tracks=track_table, msd=msd, D=D, region=region, surface=surface,
        surface_x=surface_x, surface_h=surface_h, failure=failure, force=force, theory=theory,
        stress=stress, packing=_packing_order(positions, k), band_inertial=band_inertial)
    result.metrics = run_metrics(result, run, manifest, bin_size, window, layer, diffusion_info,
                              rho_bulk, (packing, packing_last), thickness, wall_source,
                              metrics_warnings)
    return result


def _packing_order(positions, k, most: int = PACKING_FRAMES) -> pd.DataFrame:
    """Mean local hexatic order |psi6| of up to `most` frames spread evenly over the run, the
    first and the last among them (grains present in each), with their cycle and phase: the
    pile's order through the cycles."""
    frames = np.unique(np.linspace(0, len(positions) - 1, min(len(positions), most)).astype(int))
    values = []
    for frame in positions[frames]:
        ok = np.isfinite(frame).all(axis=1)
        values.append(psi6_mean(frame[ok, X], frame[ok, Z]) if ok.sum() > 6 else np.nan)
    return pd.DataFrame({"frame": frames, "cycle": frames // k, "phase_rad": 2 * np.pi * (frames % k) / k,
                         "psi6_mean": values})


def _frames_per_cycle(run: Run, given) -> int:
    stored = run.frames_per_cycle
    if stored is None and run.steps_per_cycle and len(run.step) > 1:
        interval = int(run.step[1] - run.step[0])
        if interval > 0 and run.steps_per_cycle % interval == 0:
            stored = run.steps_per_cycle // interval
    if given is None:
        if stored is None:
            raise AnalysisError(
                f"{run.path}: the file does not say how many frames make a cycle; give "
                "frames_per_cycle (--frames-per-cycle K, e.g. 2 for frames at both extremes)",
                option="frames_per_cycle")
        return int(stored)
    if isinstance(given, bool) or int(given) != given or given < 1:
        raise AnalysisError(f"frames_per_cycle = {given!r}: must be an integer >= 1",
                            option="frames_per_cycle")
    if stored is not None and int(given) != stored:
        raise AnalysisError(f"frames_per_cycle = {given}: {run.path} says {stored} frames per "
                            "cycle; leave the option out", option="frames_per_cycle")
    return int(given)


def _check_even_steps(run: Run) -> None:
    gaps = np.diff(np.asarray(run.step, np.int64))
    if len(gaps) and not (gaps == gaps[0]).all():
        raise AnalysisError(f"{run.path}: frames are not evenly spaced in steps (intervals "
                            f"{sorted(set(gaps.tolist()))[:4]}...), so they cannot be paired by "
                            "phase; ingest a complete stroboscopic dump")


def _radius(run: Run) -> np.ndarray:
    if run.radius is None:
        raise AnalysisError(f"{run.path}: the file has no grain radius; the dump needs a "
                            "`radius` column")
    radius = np.asarray(run.radius, float).copy()
    if "radius" in run.elements:  # a grain missing from the first frame takes a later radius
        later = np.nanmax(np.where(np.asarray(run.elements["radius"]) > 0,
                                   run.elements["radius"], np.nan), axis=0)
        radius = np.where(np.isfinite(radius) & (radius > 0), radius, later)
    return radius


def _wall_positions(run: Run, scene: dict, k: int):
    """Wall face x per frame (m), and where it came from; None if nothing says."""
    bulldozer = scene.get("bulldozer") or {}
    amplitude = bulldozer.get("amplitude_m")
    phase = 2 * np.pi * (np.arange(len(run.step)) % k) / k
    if amplitude is not None:
        if bulldozer.get("waveform", "cosine") == "triangle":
            return amplitude * (1 - np.abs(1 - phase / np.pi)), "scene"
        return amplitude * (1 - np.cos(phase)) / 2, "scene"
    force = run.force
    if "wall_x_m" in force and len(force):
        return np.interp(run.step, force["step"], force["wall_x_m"]), "force series"
    return None, None


def _height_near_wall(x, h, diameter):
    near = (x > diameter) & (x < 4 * diameter) & np.isfinite(h)
    return float(np.median(h[near])) if near.any() else float(np.nanmax(h))


def _height_at_wall(x, h, wall_x, diameter):
    """Pile height at the wall per frame, m: the median surface height of the bins whose centres
    lie within WALL_BINS_DIAMETERS of the wall face."""
    dist = x[None, :] - np.asarray(wall_x)[:, None]
    near = np.where((dist > 0) & (dist <= WALL_BINS_DIAMETERS * diameter), h, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no grain at the wall
        return np.nanmedian(near, axis=1)


def _track_grains(frame, complete, h0, wall_x):
    candidates = np.flatnonzero(complete)
    extent = np.nanmax(frame[candidates, X]) - wall_x
    points = np.array([(wall_x + a * h0, b * h0) for a, b in TRACK_POINTS_H0 if a * h0 < extent])
    if len(points) == 0:
        points = np.array([(wall_x + 0.5 * extent, 0.5 * h0)])
    found = candidates[nearest_grains(frame[candidates], points)]
    _, first = np.unique(found, return_index=True)
    return found[np.sort(first)]


def _regions(strobe, complete, surface_x, strobe_h, layer):
    """Region of each grain by its mean position over the frames at phase 0: "wall" within
    `layer` of the wall's rest position x = 0, else "surface" within `layer` below the mean
    free surface, else "bulk"; None for incomplete grains."""
    mean = np.nanmean(strobe, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        h = np.nanmean(strobe_h, axis=0)
    spacing = surface_x[1] - surface_x[0] if len(surface_x) > 1 else 1.0
    index = np.clip(np.floor((mean[:, X] - (surface_x[0] - spacing / 2)) / spacing).astype(int),
                    0, len(surface_x) - 1)
    depth = h[index] - mean[:, Z]
    labels = np.where(mean[:, X] < layer, "wall", np.where(depth < layer, "surface", "bulk"))
    return np.where(complete, labels, None).astype(object)


def _flowing(strobe, complete, fld):
    """"flowing" for a grain whose mean position over the frames at phase 0 lies in a flowing cell
    of the mean field (`convection.flowing_cells`: the roll, the surface flow), "static" for one in
    a cell that does not flow (or has too few samples), None if incomplete."""
    mean = np.nanmean(strobe, axis=0)
    moving = flowing_cells(fld)
    ix = np.clip(np.searchsorted(fld.x_edges, mean[:, X], side="right") - 1, 0, len(fld.x_edges) - 2)
    iz = np.clip(np.searchsorted(fld.z_edges, mean[:, Z], side="right") - 1, 0, len(fld.z_edges) - 2)
    ok = complete & np.isfinite(mean[:, X]) & np.isfinite(mean[:, Z])
    labels = np.where(moving[ix, iz], "flowing", "static")
    return np.where(ok, labels, None).astype(object)


def _max_lag(n_cycles, given):
    if given is not None:
        if int(given) != given or given < 2:
            raise AnalysisError(f"max_lag = {given!r}: must be an integer >= 2", option="max_lag")
        if n_cycles < 3:
            return None
        return int(min(given, n_cycles - 1))
    if n_cycles < 3:
        return None
    return int(min(MAX_LAG_CYCLES, max(2, n_cycles // 2), n_cycles - 1))


def _diffusion(start, step, extent, bin_size, max_lag, labels, motion=None):
    """MSD and D globally, per region and per motion class (flowing, static), on a grid coarse
    enough for a small bias of D."""
    for coarsen in range(1, MAX_COARSEN + 1):
        edges = grid_edges(extent, coarsen * bin_size)
        cell, inside = cell_index(start[..., X].ravel(), start[..., Z].ravel(), *edges)
        counts = np.bincount(cell[inside])
        per_cell = float(np.median(counts[counts > 0]))
        if per_cell >= SAMPLES_PER_LAG * max_lag:
            break
    fluct = fluctuations(start, step, *edges, min_count=10)
    grain_msd = msd_per_grain(accumulated_paths(fluct), max_lag=max_lag)
    fit = (1, max_lag)
    msd = pd.concat({"all": ensemble_msd(grain_msd)}, names=["region"])
    D = diffusion_coefficients(grain_msd, fit_lags=fit)
    for names, lab_all in ((REGIONS, labels), (MOTION_REGIONS, motion)):
        if lab_all is None:
            continue
        present = [r for r in names if (lab_all == r).any()]
        if present:
            mask = np.isin(lab_all, present)
            lab = lab_all[mask].astype(str)
            msd = pd.concat([msd, ensemble_msd(grain_msd[mask], lab)])
            D = pd.concat([D, diffusion_coefficients(grain_msd[mask], lab, fit_lags=fit)])
    D = D.reindex([r for r in ("all", *REGIONS, *MOTION_REGIONS) if r in D.index])
    # the intercept c of MSD = 2 D lag + c, for the figure's fit lines
    mean_lag = float(np.mean(np.unique(msd.index.get_level_values("lag_cycles"))))
    for comp in ("xx", "zz"):
        mean_msd = msd[f"msd_{comp}"].groupby(level="region").mean()
        D[f"intercept_{comp}"] = mean_msd - 2 * D[f"D_{comp}"] * mean_lag
    info = {"D_max_lag_cycles": max_lag, "D_cell_m": float(coarsen * bin_size),
            "D_samples_per_cell": per_cell, "D_bias_estimate": 3.0 * max_lag / per_cell}
    return msd, D, info


def _bulk_density(frame, radius, scene, surface_x, h, wall_x, diameter):
    """Bulk density (kg/m^3) and area fraction of the packing in one frame.

    Each grain carries the mass of a cylinder of its diameter and the layer thickness (as the
    decks set it), so the bulk density is the grain density times the fraction of the x-z plane
    the grains' discs cover. That fraction is measured on a grid of points (spacing a tenth of a
    diameter, at most ~1e5 points) inside the pile, two diameters away from the wall, the floor,
    the far end and the free surface of that frame.
    """
    density = (scene.get("grains") or {}).get("density_kg_m3")
    ok = np.isfinite(frame).all(axis=1)
    xy, r = frame[ok][:, [X, Z]], radius[ok]
    lo_x, hi_x = wall_x + 2 * diameter, np.nanmax(xy[:, 0]) - 2 * diameter
    top = np.nanmax(h) - 2 * diameter
    if hi_x <= lo_x or top <= 2 * diameter:
        return None, None
    spacing = max(diameter / 10, math.sqrt((hi_x - lo_x) * top / 1e5))
    gx, gz = np.meshgrid(np.arange(lo_x, hi_x, spacing), np.arange(2 * diameter, top, spacing),
                         indexing="ij")
    spacing_h = surface_x[1] - surface_x[0]
    column = np.clip(np.floor((gx - (surface_x[0] - spacing_h / 2)) / spacing_h).astype(int),
                     0, len(surface_x) - 1)
    inside = gz < np.nan_to_num(h, nan=-np.inf)[column] - 2 * diameter
    points = np.column_stack([gx[inside], gz[inside]])
    if len(points) == 0:
        return None, None
    n_near = min(8, len(xy))
    dist, idx = cKDTree(xy).query(points, k=n_near)
    dist, idx = dist.reshape(len(points), -1), idx.reshape(len(points), -1)
    covered = (dist < r[idx]).any(axis=1)
    fraction = float(covered.mean())
    return (density * fraction if density is not None else None), fraction


def _lid_load_Pa(scene: dict, thickness) -> float:
    """The lid's weight over the pile's length and the layer's thickness, Pa (0 without a lid)."""
    mass = (scene.get("lid") or {}).get("mass_kg")
    length = (scene.get("geometry") or {}).get("length_m")
    if not mass or not length or not thickness:
        return 0.0
    return float(mass) * GRAVITY_M_S2 / (float(length) * float(thickness))


def _force_series(run: Run, k: int):
    force = run.force
    if "P_N" not in force or not len(force):
        return None
    force = force.copy()
    if "cycle" not in force:
        interval = int(run.step[1] - run.step[0]) if len(run.step) > 1 else None
        if not interval:
            return None
        force["cycle"], force["phase"] = cycle_phase(force["step"], interval * k)
    return force


def _theory(scene: dict):
    """The Coulomb prediction for the scene's macroscopic friction angles (None if not given)."""
    material = scene.get("material") or {}
    phi = material.get("bulk_friction_deg")
    if phi is None:
        return None
    phi_w = material.get("bulk_wall_friction_deg", material.get("wall_friction_deg", 0.0))
    try:
        return predict(float(phi), float(phi_w), 0.0)
    except coulomb.InputError as exc:
        return {"phi_deg": phi, "phi_w_deg": phi_w, "error": str(exc)}
