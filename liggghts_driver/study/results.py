"""Results that accumulate: one small JSON file per finished run under `<root>/results/<study>/`.

A record holds what a report needs from a run without its folder: the overrides, the scene, the
derived numerics, the metrics, the cost and the provenance of the manifest, and whatever a flow
adds under `measured` (the reproduction's per-run numbers and figure data). The files are meant
to be committed (`runs/results/` is tracked, the run folders are not), so that a study can grow
across machines and days and a report can be rewritten from them alone.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from ..runfolder import read_manifest, write_text_atomic
from ..checkpoints import on_the_way, same_but_length, stopped_as_asked
from ..runner import done_for, same_scene
from ..scene import stated_of
from .spec import DEFAULT_ROOT, Study

SCHEMA = "embankment.result/1"
RESULTS_DIR = "results"
# manifest entries a record keeps; the rest (file names, pids, the report's text) belong to the folder
KEPT = ("status", "scene", "scene_sha256", "derived", "np", "host", "started", "ended", "wall_s",
        "liggghts_version", "previous_attempts", "packing_source", "resumed_from_cycle",
        "extended_from_cycle", "grains", "frames", "max_overlap_rel", "overlap_cycles", "warnings",
        "particle_steps", "particle_steps_per_s", "liggghts_loop_s", "liggghts_loop_s_by_stage", "steady",
        "until_steady", "provenance", "metrics")


def results_dir(study: Study, root: str | Path = DEFAULT_ROOT) -> Path:
    return Path(root) / RESULTS_DIR / study.name


def record_path(study: Study, run_id: str, root: str | Path = DEFAULT_ROOT) -> Path:
    return results_dir(study, root) / f"{run_id}.json"


def read_record(path: Path) -> dict | None:
    try:
        rec = json.loads(Path(path).read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    return rec if isinstance(rec, dict) and rec.get("schema") == SCHEMA else None


def is_recorded(run, record: dict | None) -> bool:
    """Whether the run's result file (`record_path`; `run` a StudyRun) holds this scene's finished run, so
    that a study grows across machines: a run recorded elsewhere is not run again here. For an
    until-steady scene the recorded scene holds the cycles actually run; it counts when it stopped
    (steady, or at this scene's upper bound) and states the same otherwise. A record written
    before records kept `until_steady` counts when it ended below the bound (such a run only
    stops early when steady)."""
    if not record or record.get("status") != "done":
        return False
    if same_scene(record, run.scene):
        return True
    b = run.scene.bulldozer
    cycles = ((record.get("scene") or {}).get("bulldozer") or {}).get("cycles")
    if not b.until_steady or not isinstance(cycles, int):
        return False
    steady = record.get("until_steady")
    stopped = stopped_as_asked(steady, b) if steady is not None else cycles < b.cycles
    stated = stated_of(record.get("scene"))
    if not stopped or stated is None:
        return False
    wanted = run.scene.stated()
    for d in (stated, wanted):
        d.get("bulldozer", {}).pop("cycles", None)
    return stated == wanted


def is_extendable(manifest: dict | None, scene) -> bool:
    """Whether a run folder's manifest is a finished run of `scene` but for where it stops
    (`checkpoints.RUN_LENGTH_KEYS`), within the cycles `scene` allows and not past a stop it could
    make (`checkpoints.on_the_way`), and not a stop it asks for: a run `scene` goes on from rather
    than one it stands for."""
    m = manifest or {}
    stated = stated_of(m.get("scene"))
    cycles = ((m.get("scene") or {}).get("bulldozer") or {}).get("cycles")
    return (m.get("status") == "done" and stated is not None and isinstance(cycles, int)
            and same_but_length(stated, scene.stated()) and on_the_way(m.get("until_steady"), cycles, scene.bulldozer)
            and not done_for(m, scene))


def make_record(study: Study, run, manifest: dict) -> dict:
    """The record of a finished run from its manifest (`run` a StudyRun)."""
    kept = {k: manifest.get(k) for k in KEPT if k in manifest}
    metrics = dict(kept.get("metrics") or {})
    metrics.pop("path", None)  # where the HDF5 file was on the machine that ran it
    kept["metrics"] = metrics
    hdf5 = manifest.get("hdf5")
    wall, np_ = manifest.get("wall_s"), manifest.get("np") or 1
    return {"schema": SCHEMA, "study": study.name, "run_id": run.id, "overrides": run.overrides,
            **kept,
            "hdf5_sha256": (manifest.get("file_sha256") or {}).get(hdf5) if hdf5 else None,
            "cost": {"wall_s": wall, "np": np_, "core_s": wall * np_ if wall is not None else None,
                     "core_s_all_attempts": core_s_all_attempts(manifest),
                     "particle_steps_per_s": manifest.get("particle_steps_per_s"),
                     "grains": manifest.get("grains"),
                     "cycles": ((manifest.get("scene") or {}).get("bulldozer") or {}).get("cycles")}}


def core_s_all_attempts(manifest: dict) -> float | None:
    """Core-seconds of every attempt a run folder's manifest (or a record of it) saw (legs an until-steady run was extended by,
    and the part of an interrupted attempt redone from its last checkpoint, included): what the
    run cost the machine, where `core_s` is its last attempt only. Earlier attempts are taken to
    have run with the last attempt's np (a manifest's attempts do not record theirs)."""
    wall, np_ = manifest.get("wall_s"), manifest.get("np") or 1
    if wall is None:
        return None
    earlier = [a.get("wall_s") for a in manifest.get("previous_attempts") or []]
    return (wall + sum(w for w in earlier if isinstance(w, (int, float)))) * np_


def is_current(record: dict | None, manifest: dict) -> bool:
    """True when the record was made from this manifest's run and analysis (an extended, re-run or
    newly post-processed folder is not)."""
    hdf5 = manifest.get("hdf5")
    return bool(record) and record.get("ended") == manifest.get("ended") \
        and record.get("scene_sha256") == manifest.get("scene_sha256") \
        and record.get("hdf5_sha256") == ((manifest.get("file_sha256") or {}).get(hdf5) if hdf5 else None)


def update_records(study: Study, root: str | Path = DEFAULT_ROOT, measure=None, runs=None,
                   version=None) -> list[Path]:
    """Write the record of every done run folder of the study (or of `runs`, StudyRuns of it)
    whose record is missing or out of date; `measure(folder) -> dict` adds a flow's numbers under
    `measured` (a record without them, or whose `measured["version"]` is not `version`, is
    measured again when `measure` is given: the measure's code changed). Return the paths written:
    none for a study that keeps no records (`Study.records`)."""
    if not study.records:
        return []
    if runs is None:
        from .adopt import adopt_earlier_ids

        adopt_earlier_ids(study, root)
    written, recorded = [], []
    for run in study.runs if runs is None else runs:
        folder = study.directory(root) / run.id
        manifest = read_manifest(folder)
        if not manifest or manifest.get("status") != "done" or is_extendable(manifest, run.scene):
            continue    # unfinished, or a shorter run this one is to extend
        path = record_path(study, run.id, root)
        old = read_record(path)
        measured = old.get("measured") if old else None
        if is_current(old, manifest) and (measure is None or (measured and measured.get("version") == version)):
            continue
        rec = make_record(study, run, manifest)
        if measure is not None:
            rec["measured"] = measure(folder)
        elif is_current(old, manifest) and old.get("measured"):
            rec["measured"] = old["measured"]
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, record_text(rec))
        written.append(path)
        recorded.append(run)
    from .adopt import drop_superseded

    drop_superseded(study, recorded, root)
    return written


def record_text(rec: dict) -> str:
    """Standard JSON with one top-level entry per line, each compact: small, and a diff names the
    entries that changed."""
    lines = [f"{json.dumps(k)}: {json.dumps(v, separators=(',', ':'), allow_nan=False)}"
             for k, v in strict_json(rec).items()]
    return "{\n" + ",\n".join(lines) + "\n}\n"


def strict_json(value):
    """The value with NaN and infinities as null, so that the file is standard JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def study_records(study: Study, root: str | Path = DEFAULT_ROOT) -> tuple[dict[str, dict], list[str]]:
    """The records of the study's runs found under results/ (run id -> record), and the ids of the
    runs without one. Records of runs the study no longer has are ignored."""
    found, missing = {}, []
    for run in study.runs:
        rec = read_record(record_path(study, run.id, root))
        if rec is not None and rec.get("status") == "done":
            found[run.id] = rec
        else:
            missing.append(run.id)
    return found, missing


def records_table(study: Study, root: str | Path = DEFAULT_ROOT):
    """One row per recorded run: run_id, the overrides as columns (dotted keys) and as JSON,
    wall_s, np, core_s, particle_steps_per_s, grains, cycles and `metrics.<name>` columns; from
    the result files alone."""
    import pandas as pd

    from .spec import flatten

    records, _ = study_records(study, root)
    keys = list(dict.fromkeys(k for r in study.runs for k in r.overrides))
    rows = []
    for run_id, rec in records.items():
        row = {"run_id": run_id, "status": rec.get("status"),
               **{k: rec["overrides"].get(k) for k in keys}, "overrides": json.dumps(rec["overrides"]),
               **(rec.get("cost") or {})}
        row.update({f"metrics.{k}": v for k, v in flatten(rec.get("metrics") or {}).items()
                    if not isinstance(v, (list, dict))})
        rows.append(row)
    return pd.DataFrame(rows)
