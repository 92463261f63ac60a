"""The reproduction's measurements of one run as plain JSON, and back: what a tracked result file
keeps so that the report (numbers and figures) can be rewritten without the run folder.

`measured_record(hdf5)` measures a run (`measurements.measure_run`) and keeps its row, its
per-cycle table and the few arrays the report's figures draw (the last frame's packing, the wall
position, the mean fields of the steady window and the tracks), rounded to 1 um and 1e-9 m per
cycle (some 30-60 kB a run). `from_record(measured)` gives back (row, per_cycle, {"full", "steady"}) in the shapes
`measure_run` returns, the analyses as `FigureData` carrying only what the figures read.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.io.store import jsonable
from analysis.physics.convection import MeanField
from analysis.reports.measurements import measure_run

MEASURE_VERSION = 3     # raised when measure_run's numbers change: records of an older one are measured again
POSITION_DECIMALS = 6   # m: 1 um
FIELD_DECIMALS = 9      # m per cycle
PACKING = ("positions_last_xz_m", "radius_m", "wall_x_last_m")
FIELD_ARRAYS = ("x_edges", "z_edges", "u", "w", "stderr_u", "stderr_w", "count")


@dataclass
class FigureData:
    """The part of an `analysis.compute.Analysis` the report's figures draw."""

    positions_last: np.ndarray
    radius: np.ndarray
    wall_x: np.ndarray | None
    field: MeanField
    push: MeanField | None
    pull: MeanField | None
    tracks: pd.DataFrame


def _array(a, decimals):
    a = np.asarray(a, dtype=float)
    return np.round(a, decimals).tolist()


def _field(f: MeanField | None):
    if f is None:
        return None
    return {name: _array(getattr(f, name), 0 if name == "count" else FIELD_DECIMALS) for name in FIELD_ARRAYS}


def _unfield(d) -> MeanField | None:
    if d is None:
        return None
    return MeanField(**{name: np.array(d[name], dtype=float) for name in FIELD_ARRAYS})


# what the report draws of each analysis: the tracks of the whole run, the fields of the steady window
DRAWN = {"full": ("tracks",), "steady": ("field", "push", "pull")}


def figure_record(res, parts=("field", "push", "pull", "tracks")) -> dict:
    """The packing of the last frame, the wall and the `parts` of one Analysis that the figures
    draw, as lists (NaN as null); the parts left out come back empty."""
    out = {"positions_last_xz_m": _array(res.positions_last[:, [0, 2]], POSITION_DECIMALS),
           "radius_m": _array(res.radius, POSITION_DECIMALS + 1),
           "wall_x_last_m": None if res.wall_x is None else float(res.wall_x[-1])}
    out.update({k: _field(getattr(res, k)) for k in ("field", "push", "pull") if k in parts})
    if "tracks" in parts:
        out["tracks"] = res.tracks.round({"x_m": POSITION_DECIMALS, "y_m": POSITION_DECIMALS,
                                          "z_m": POSITION_DECIMALS}).to_dict(orient="list")
    return jsonable(out)


def figure_data(d: dict) -> FigureData:
    xz = np.array(d["positions_last_xz_m"], dtype=float).reshape(-1, 2)
    positions = np.column_stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]])
    wall = d["wall_x_last_m"]
    columns = d.get("tracks") or {}
    tracks = pd.DataFrame(columns).astype({c: float for c in ("x_m", "y_m", "z_m", "phase_rad") if c in columns})
    return FigureData(positions, np.array(d["radius_m"], dtype=float),
                      None if wall is None else np.array([wall], dtype=float),
                      _unfield(d.get("field")), _unfield(d.get("push")), _unfield(d.get("pull")), tracks)


def measured_record(hdf5_path, figures: bool = True) -> dict:
    """Measure a run from its HDF5 file into the JSON-able record kept under `measured`; without
    `figures`, only its numbers (some 5 kB instead of some 50)."""
    row, per_cycle, analyses = measure_run(hdf5_path)
    out = {"version": MEASURE_VERSION, "row": row, "per_cycle": {"cycle": [int(c) for c in per_cycle.index],
                                     **{c: per_cycle[c].tolist() for c in per_cycle.columns}}}
    if figures:
        drawn = {k: figure_record(v, DRAWN[k]) for k, v in analyses.items()}
        # the windows end on the same frame: its packing is kept once, at the top
        shared = {k: drawn["full"][k] for k in PACKING if all(d.get(k) == drawn["full"][k] for d in drawn.values())}
        out["figures"] = {**shared, **{k: {kk: vv for kk, vv in d.items() if kk not in shared}
                                       for k, d in drawn.items()}}
    return jsonable(out)


def from_record(measured: dict) -> tuple[dict, pd.DataFrame, dict]:
    """(row, per_cycle, {"full", "steady"} FigureData) from a `measured_record`; nulls as NaN."""
    row = {k: (np.nan if v is None else v) for k, v in measured["row"].items()}
    pc = dict(measured["per_cycle"])
    index = pd.Index(pc.pop("cycle"), name="cycle")
    per_cycle = pd.DataFrame({k: pd.to_numeric(pd.Series(v, dtype=object), errors="coerce").to_numpy()
                              for k, v in pc.items()}, index=index)
    figures = measured.get("figures", {})
    shared = {k: figures[k] for k in PACKING if k in figures}
    return row, per_cycle, {k: figure_data({**shared, **v}) for k, v in figures.items() if k not in PACKING}
