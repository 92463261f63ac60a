"""The /analysis group of a run's HDF5 file: `write_analysis` stores a computed analysis,
`read_analysis` reads it back into arrays and DataFrames (SI units, a `unit` attribute on each
dataset). The layout is described in docs/analysis.md.
"""
from __future__ import annotations

import json
import os
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from ..errors import AnalysisError
from .temporaries import remove_stale, temporary_path


GROUP = "analysis"


def write_analysis(path, res) -> None:
    """Store `res` (a `compute.Analysis`) under /analysis of the HDF5 file, replacing an older one.

    The file itself is never opened for writing: the analysis goes into a copy of it
    (`.NAME.PID.tmp`: every group but the older /analysis, copied as stored, chunks and filters
    kept), renamed over it once complete. Whatever happens on the way (a full disk, a kill), the
    trajectory and the older /analysis stay as they were; the copy needs as much free space as
    the file.
    """
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"{path}: no such HDF5 file")
    remove_stale(path)
    tmp = temporary_path(path)
    try:
        with h5py.File(path, "r") as src, h5py.File(tmp, "w", libver=src.libver) as dst:
            dst.attrs.update(src.attrs)
            for name in src:
                if name != GROUP:
                    src.copy(src[name], dst, name=name)
            _write_group(dst.create_group(GROUP), res)
        os.replace(tmp, path)
    except OSError as exc:
        raise AnalysisError(f"{path}: the analysis could not be written, the file is left as it "
                            f"was ({exc})") from None
    finally:
        tmp.unlink(missing_ok=True)


def _write_group(g: h5py.Group, res) -> None:
    g.attrs["metrics_json"] = json.dumps(res.metrics)
    g.attrs["frames_per_cycle"] = res.frames_per_cycle
    g.attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")

    conv = g.create_group("convection")
    conv.attrs["description"] = ("mean displacement per cycle, binned by start position; "
                                 "arrays [ix, iz]; u = dpsi/dz, w = -dpsi/dx")
    fld = res.field
    _array(conv, "x", fld.x, "m")
    _array(conv, "z", fld.z, "m")
    _array(conv, "x_edges", fld.x_edges, "m")
    _array(conv, "z_edges", fld.z_edges, "m")
    _field(conv, fld, "m/cycle")
    _array(conv, "psi", res.psi, "m^2/cycle")
    _array(conv, "divergence", res.div, "1/cycle")
    conv.attrs["divergence_ratio"] = res.metrics["divergence_ratio"] if \
        res.metrics["divergence_ratio"] is not None else np.nan
    for half, hf in (("push", res.push), ("pull", res.pull)):
        if hf is not None:
            sub = g.create_group(half)
            sub.attrs["description"] = (f"mean displacement over the {half} half cycle, on the "
                                        "grid of /analysis/convection")
            _field(sub, hf, "m/half cycle")
    _table(g, "tracks", res.tracks)
    if getattr(res, "packing", None) is not None:
        _table(g, "packing", res.packing)

    if res.msd is not None:
        diff = g.create_group("diffusion")
        lags = np.unique(res.msd.index.get_level_values("lag_cycles"))
        regions = list(res.D.index)
        _array(diff, "lag", lags, "cycles")
        stacked = np.stack([res.msd.loc[r][["msd_xx", "msd_zz"]].to_numpy() for r in regions])
        _array(diff, "msd", stacked[0], "m^2").attrs["columns"] = json.dumps(["xx", "zz"])
        _array(diff, "msd_region", stacked, "m^2").attrs["regions"] = json.dumps(regions)
        for name in ("D_xx", "D_xx_err", "D_zz", "D_zz_err"):
            _array(diff, name, float(res.D.loc["all", name]), "m^2/cycle")
        _table(diff, "coefficients", res.D.reset_index())
        for key in ("D_max_lag_cycles", "D_cell_m", "D_bias_estimate", "D_layer_m"):
            if res.metrics.get(key) is not None:
                diff.attrs[key] = res.metrics[key]
    region = np.array(["" if r is None else r for r in res.region])
    g.create_dataset("grain_region", data=region.astype(h5py.string_dtype()))

    surf = g.create_group("surface")
    _table(surf, "series", res.surface)
    _array(surf, "x", res.surface_x, "m")
    _array(surf, "h", res.surface_h, "m")
    if res.failure is not None:
        _table(g, "failure", res.failure)
    if getattr(res, "band_inertial", None) is not None:
        _table(g, "band_inertial", res.band_inertial)
    if res.force is not None:
        _table(g, "force", res.force.reset_index())
    if res.theory is not None:
        g.attrs["theory_json"] = json.dumps(jsonable(res.theory))
    if getattr(res, "stress", None) is not None:
        _write_stress(g.create_group("stress"), res.stress)


STRESS_FIELDS = (("density", "kg/m^3"), ("sigma_xx", "Pa"), ("sigma_zz", "Pa"), ("sigma_xz", "Pa"),
                 ("asymmetry", "Pa"), ("pressure", "Pa"), ("deviator", "Pa"), ("phi_mob", "deg"))


def _write_stress(g: h5py.Group, stress) -> None:
    """/analysis/stress: the coarse-grained fields (frames, nz, nx) of a `stress_stage.StressMaps`."""
    g.attrs["description"] = ("coarse-grained stress of the frames with contacts, (frames, nz, nx) on the "
                              "cell centres x, z; compression positive; sigma_xz the symmetric part")
    for key in ("cell_m", "width_m", "thickness_m", "min_density_kg_m3"):
        g.attrs[key] = float(getattr(stress, key))
    g.attrs["phi_deg"] = np.nan if stress.phi_deg is None else float(stress.phi_deg)
    _array(g, "x", stress.x, "m")
    _array(g, "z", stress.z, "m")
    _array(g, "frame", stress.frames)
    _array(g, "step", stress.step)
    for name, unit in STRESS_FIELDS:
        _array(g, name, getattr(stress, name), unit)
    if stress.failure is not None:
        _array(g, "failure", stress.failure.astype(np.uint8), "1")
    _array(g, "wall_fx_N", stress.wall_fx_N, "N")
    if stress.wall_force is not None:
        _table(g, "wall_force", stress.wall_force)
    if stress.overburden is not None:
        _table(g, "overburden", stress.overburden)


def _array(group, name, data, unit=None):
    data = np.asarray(data)
    compress = {"compression": "gzip", "shuffle": True} if data.size > 256 else {}
    ds = group.create_dataset(name, data=data, **compress)
    if unit:
        ds.attrs["unit"] = unit
    return ds


def _field(group, fld, unit):
    for name in ("u", "w", "stderr_u", "stderr_w"):
        _array(group, name, getattr(fld, name), unit)
    _array(group, "count", fld.count)


_UNITS = (("_deg", "deg"), ("_rad", "rad"), ("_m", "m"), ("_N", "N"), ("_per_s", "1/s"), ("_s", "s"),
          ("_kg_m3", "kg/m^3"), ("_Pa", "Pa"))


def _table(group, name, table: pd.DataFrame):
    """A table as a group of equally long 1-D datasets, one per column, in order."""
    sub = group.create_group(name)
    sub.attrs["columns"] = json.dumps([str(c) for c in table.columns])
    for column in table.columns:
        values = table[column].to_numpy()
        if values.dtype == object or values.dtype.kind in "US":
            values = np.array(["" if v is None else str(v) for v in values],
                              dtype=h5py.string_dtype())
        ds = sub.create_dataset(str(column), data=values)
        unit = next((u for suffix, u in _UNITS if str(column).endswith(suffix)), None)
        if unit:
            ds.attrs["unit"] = unit
    return sub


def read_table(group) -> pd.DataFrame:
    """A table written by `write_analysis` back into a DataFrame."""
    columns = json.loads(group.attrs["columns"])
    data = {}
    for c in columns:
        ds = group[c]
        data[c] = ds.asstr()[()] if h5py.check_string_dtype(ds.dtype) else ds[()]
    return pd.DataFrame(data, columns=columns)


def read_analysis(path) -> dict:
    """/analysis of an HDF5 file: {"metrics": dict, "convection": {name: array}, "push", "pull",
    "diffusion": {...}, "surface": {"series": DataFrame, "x", "h"}, "tracks", "failure",
    "force": DataFrames}; KeyError if the file has none."""
    with h5py.File(path, "r") as f:
        g = f[GROUP]
        out = {"metrics": json.loads(g.attrs["metrics_json"])}
        for name, node in g.items():
            if isinstance(node, h5py.Dataset):
                out[name] = node.asstr()[()] if h5py.check_string_dtype(node.dtype) else node[()]
            elif "columns" in node.attrs:
                out[name] = read_table(node)
            else:
                out[name] = {key: (read_table(item) if isinstance(item, h5py.Group)
                                   else item[()]) for key, item in node.items()}
    return out


def jsonable(value):
    """NaN and inf to None, numpy scalars to Python numbers, recursively."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value
