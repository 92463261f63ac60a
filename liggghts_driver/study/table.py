"""The summary of a study: one row per run from the run folders' manifests, written as
study.csv, study.parquet and study.h5 in the study folder."""
from __future__ import annotations

import importlib.util
import json
import socket
from pathlib import Path

from ..runfolder import atomic_path, is_locked, read_manifest
from .results import is_recorded, read_record, record_path, update_records
from .running import run_progress
from .spec import DEFAULT_ROOT, Study, flatten

# manifest entries copied into the summary, after the run id and the override columns
MANIFEST_COLUMNS = ("status", "reason", "post_error", "wall_s", "particle_steps_per_s", "grains", "started", "ended")
# and `refused`: why the last attempt did not start, when it was refused after the run recorded here
NUMERIC_COLUMNS = ("wall_s", "particle_steps_per_s", "grains", "cycles_done", "eta_s")


def summary_table(study: Study, root: str | Path = DEFAULT_ROOT):
    """One row per run, from the run folders' manifests: `run_id`, each override as a column
    (dotted key), status, reason, post-processing error, wall time, particle-steps/s, grains,
    start and end, `refused` (why a later attempt did not start, e.g. it could not resume),
    `cycles_done` and `eta_s` (s; of running runs, from their screen output: `running.run_progress`), `packing_reused`, `packing_key`, the overrides as JSON, and the run's
    `metrics` as `metrics.<name>` columns. A run with no folder here is `done` from its result
    file when that holds its finished scene (`results.is_recorded`: run on another machine), and
    `pending` otherwise."""
    import pandas as pd

    study_dir = study.directory(root)
    keys = list(dict.fromkeys(k for r in study.runs for k in r.overrides))
    rows = []
    for run in study.runs:
        m = read_manifest(study_dir / run.id) or _from_record(study, run, root)
        if m.get("status") == "running" and m.get("host") == socket.gethostname() \
                and not is_locked(study_dir / run.id):  # its driver died without a word
            m = {**m, "status": "interrupted", "reason": "its driver is gone (the run folder is not locked)"}
        row = {"run_id": run.id, **{k: _cell(run.overrides.get(k)) for k in keys}}
        row.update({k: m.get(k) for k in MANIFEST_COLUMNS}, refused=(m.get("refused") or {}).get("reason"))
        cycles = ((m.get("scene") or {}).get("bulldozer") or {}).get("cycles")
        row.update(run_progress(study_dir / run.id, m) if m.get("status") == "running" else
                   {"cycles_done": cycles if m.get("status") == "done" else None, "eta_s": None})
        row.update(packing_reused=bool(m.get("packing_source")), packing_key=run.packing_key,
                   overrides=json.dumps(run.overrides))
        row.update({f"metrics.{k}": _cell(v) for k, v in flatten(m.get("metrics") or {}).items()})
        rows.append(row)
    df = pd.DataFrame(rows)
    df[list(NUMERIC_COLUMNS)] = df[list(NUMERIC_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    for col in df.columns:  # one type per column, so that parquet and HDF5 take it
        if df[col].dtype == object:
            values = df[col].dropna()
            if not values.map(lambda v: isinstance(v, str)).all() and not values.map(_is_number).all():
                df[col] = df[col].map(lambda v: v if v is None or isinstance(v, str) else json.dumps(v))
    return df


def _from_record(study: Study, run, root) -> dict:
    path = record_path(study, run.id, root)
    record = read_record(path)
    if not is_recorded(run, record):
        return {"status": "pending"}
    return {**record, "reason": f"its result file {path} (no run folder here)"}


def _cell(value):
    return json.dumps(value, sort_keys=True) if isinstance(value, (dict, list)) else value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def write_summary(study: Study, root: str | Path = DEFAULT_ROOT):
    """Write study.csv, study.parquet and study.h5 in the study folder and the record of each
    finished run under results/ (`results.update_records`); return the table."""
    df = summary_table(study, root)
    update_records(study, root)
    study_dir = study.directory(root)
    study_dir.mkdir(parents=True, exist_ok=True)
    _atomic(study_dir / "study.csv", lambda p: df.to_csv(p, index=False))
    if importlib.util.find_spec("pyarrow") is not None:
        _atomic(study_dir / "study.parquet", lambda p: df.to_parquet(p, index=False))
    _atomic(study_dir / "study.h5", lambda p: _write_h5(df, p, study))
    return df


def _atomic(path: Path, write) -> None:
    with atomic_path(path) as tmp:
        write(tmp)


def _write_h5(df, path: Path, study: Study) -> None:
    """/runs/<column>: one dataset per column (numbers as numbers, the rest as UTF-8 strings)."""
    import h5py
    import numpy as np
    import pandas as pd

    with h5py.File(path, "w") as f:
        f.attrs.update(study=study.name, study_file=str(study.path), base=str(study.base), n_runs=len(df))
        g = f.create_group("runs")
        names = []
        for col in df.columns:
            name = col.replace("/", "_")
            s = df[col]
            if pd.api.types.is_bool_dtype(s) or pd.api.types.is_numeric_dtype(s):
                g.create_dataset(name, data=s.to_numpy())
            else:
                text = [v if isinstance(v, str) else "" if pd.isna(v) else str(v) for v in s]
                g.create_dataset(name, data=np.array(text, dtype=object), dtype=h5py.string_dtype())
            names.append(name)
        g.attrs["columns"] = names
