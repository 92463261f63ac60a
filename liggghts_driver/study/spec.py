"""Parameter studies: a study file expanded into validated scenes, run on Dask, summarised per run.

A study file (TOML) names a base scene and the overrides applied to it, by dotted key:

    base = "../demo.toml"                     # relative to the study file
    [grid]                                    # every combination (cartesian product)
    "model.seed" = [1, 2, 3]
    [[runs]]                                  # explicit override tables, each combined with the grid
    "material.wall_friction_deg" = 0
    [[runs]]                                  # a [grid] key's own list replaces the grid's for one entry
    "bulldozer.amplitude_m" = 0.02
    "model.seed" = [1, 2, 3, 4, 5, 6]
    [cluster]                                 # kind = local | slurm | pbs, workers, cores, memory, ...

Runs go in the order [[runs]] x [grid] (each [[runs]] entry with every grid combination), or with
`order = "grid-first"` the other way round (every [[runs]] entry for the first grid combination,
then for the next): with seeds in the grid, a study stopped part-way then has every setting with
fewer seeds rather than some settings with all of them. The order changes no run id.
`calibration = "<name>"` names a folder of result files, `<root>/results/<name>/`, that calibrate
the study's base pile apart from its runs (a reproduction reads phi from its `seeds-*.json`).
`repose = "<name>"` names the result files of a study of the base pile shaken in its box
(`bulldozer.drive = "box"`): a reproduction compares its slopes with their steady slopes, the
vibrated angle of repose. `report = "docs/<file>.md"` is where `embankment reproduce` writes the
study's report (a path relative to the working directory, as `--report`; default
`docs/<study name>.md`).

Each run lives in `<root>/<study name>/<run id>/`, a run folder of `run_scene`; the id is a readable
prefix of its overrides plus a hash of the resolved scene, so the same scene keeps its folder.
Runs sharing a `packing_key` start from the settled pile of the first of them. The summary
(`study.csv`, `study.parquet`, `study.h5`) is built from the run folders' manifests only.

This module reads and expands the study file; `worker` runs one run in a Dask task, `cluster`
opens the Dask cluster, `schedule` drives the study, `table` writes its summary.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InvalidInput, RunInterrupted, SceneError, UsageError
from ..runner import packing_key, scene_hash
from ..scene import NAME_RE, Scene, TomlFileProblem, apply_overrides, read_toml, scene_from_dict

DEFAULT_ROOT = Path("runs")
CLUSTER_KINDS = ("local", "slurm", "pbs")
BATCH_WORKERS = 10  # default number of batch jobs (slurm, pbs) when neither the file nor --workers says
MAX_LISTED = 40


class StudyError(InvalidInput):
    """An invalid study: problems of the file itself, or of runs whose scene does not validate.

    `problems` holds (run id or None, overrides, key, value, rule) tuples.
    """

    def __init__(self, problems: list[tuple[str | None, dict, str, object, str]], source: str | None = None):
        self.problems = problems
        self.source = source
        lines = []
        for run_id, overrides, key, value, rule in problems[:MAX_LISTED]:
            where = f"run {run_id} ({_overrides_text(overrides)})" if run_id else (source or "study")
            lines.append(f"{where}: {key} = {value!r}: {rule}")
        if len(problems) > MAX_LISTED:
            lines.append(f"... and {len(problems) - MAX_LISTED} more")
        super().__init__("invalid study, nothing was run\n  " + "\n  ".join(lines))


class StudyInterrupted(RunInterrupted):
    """Ctrl-C or SIGTERM stopped the study; its runs in flight are marked interrupted."""


# ---------------------------------------------------------------------------------- the study file

@dataclass(frozen=True)
class ClusterSpec:
    """Where the runs go; `[cluster]` of the study file, then the command line."""

    kind: str = "local"
    workers: int | None = None     # local: worker processes (default: cores of the machine / cores); batch: jobs
    np: int | None = None          # MPI processes of every run (sets [numerics] np); default the scene's
    cores: int | None = None       # cores per worker (one LIGGGHTS run at a time); default the largest np
    memory: str | None = None      # per worker; batch default 2GB
    walltime: str = "01:00:00"     # batch jobs; workers retire a little before it
    account: str | None = None
    queue: str | None = None
    interface: str | None = None   # network interface of scheduler and workers, e.g. ib0 (batch)
    retries: int = 2               # for runs whose worker was lost or that raised unexpectedly


CLUSTER_RULES = {
    "kind": (str, lambda v: v in CLUSTER_KINDS, f"must be one of {', '.join(CLUSTER_KINDS)}"),
    "workers": (int, lambda v: v >= 1, "must be an integer >= 1"),
    "np": (int, lambda v: 1 <= v <= 1024, "must be an integer within [1, 1024]"),
    "cores": (int, lambda v: v >= 1, "must be an integer >= 1"),
    "memory": (str, lambda v: parse_bytes(v) is not None, "must be a size such as \"4GB\""),
    "walltime": (str, lambda v: walltime_s(v) is not None, "must be HH:MM:SS or D-HH:MM:SS"),
    "account": (str, lambda v: bool(v), "must be a non-empty string"),
    "queue": (str, lambda v: bool(v), "must be a non-empty string"),
    "interface": (str, lambda v: bool(v), "must be a non-empty string"),
    "retries": (int, lambda v: 0 <= v <= 20, "must be an integer within [0, 20]"),
}


@dataclass(frozen=True)
class StudyRun:
    id: str
    overrides: dict[str, Any]
    scene: Scene

    @property
    def packing_key(self) -> str:
        return packing_key(self.scene)


@dataclass(frozen=True)
class Study:
    name: str
    path: Path
    base: Path
    runs: tuple[StudyRun, ...]
    cluster: ClusterSpec
    duplicates: tuple[str, ...] = ()   # override sets dropped because they resolve to an earlier run's scene
    calibration: str | None = None     # a results folder (<root>/results/<name>/) calibrating the base pile
    repose: str | None = None          # a results folder of the base pile shaken in its box (drive = box)
    report: str | None = None          # the reproduction report's Markdown file (relative to the working directory)
    selected_from: tuple[str, ...] = ()  # `selected`: the ids of every run of the study the runs were chosen from
    records: bool = True               # each finished run's result file under <root>/results/<name>/ (`update_records`)

    def directory(self, root: str | Path = DEFAULT_ROOT) -> Path:
        return Path(root) / self.name

    @property
    def run_ids(self) -> set[str]:
        """The ids of every run of the study file, those `selected` left out included: folders and
        records of these belong to a run and are never taken or dropped for another."""
        return set(self.selected_from) | {r.id for r in self.runs}

    @property
    def cores_per_run(self) -> int:
        return max(r.scene.numerics.np for r in self.runs)


ORDERS = ("runs-first", "grid-first")


def load_study(path: str | Path) -> Study:
    """Read a study file and expand it into validated runs; raise StudyError listing every problem."""
    path = Path(path)
    source = str(path)
    data = _read_toml(path, source)
    problems: list = []
    known = ("name", "base", "grid", "runs", "cluster", "order", "calibration", "repose", "report")
    for key in data:
        if key not in known:
            problems.append((None, {}, key, data[key], f"unknown key or table; known: {', '.join(known)}"))
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not NAME_RE.match(name):
        problems.append((None, {}, "name", name, "must be 1-100 characters of letters, digits, '_', '-', '.'"))
    elif name == "results":
        problems.append((None, {}, "name", name, "is reserved: <root>/results/ holds the studies' result files"))
    base_path, base = None, None
    if not isinstance(data.get("base"), str):
        problems.append((None, {}, "base", data.get("base"), "is required: the base scene file, relative to the study file"))
    else:
        base_path = (path.parent / data["base"]).resolve()
        try:
            base = read_toml(base_path)
        except TomlFileProblem as e:
            problems.append((None, {}, "base", data["base"], f"{e.rule} ({base_path})"))
    calibration, repose = data.get("calibration"), data.get("repose")
    for key, value in (("calibration", calibration), ("repose", repose)):
        if value is not None and (not isinstance(value, str) or not NAME_RE.match(value)):
            problems.append((None, {}, key, value,
                             "must name a folder of <root>/results/ (1-100 letters, digits, '_', '-', '.')"))
    report = data.get("report")
    if report is not None and (not isinstance(report, str) or not report.endswith(".md") or Path(report).is_absolute()):
        problems.append((None, {}, "report", report, "must be a relative path of a Markdown file (ending .md)"))
    cluster = _cluster_spec(data.get("cluster", {}), problems)
    order = data.get("order", "runs-first")
    if order not in ORDERS:
        problems.append((None, {}, "order", order, f"must be one of {', '.join(ORDERS)}"))
    combos = _override_sets(data.get("grid"), data.get("runs"), problems, grid_first=order == "grid-first")
    if problems:
        raise StudyError(problems, source)
    runs, duplicates = _expand(base, combos, cluster, problems)
    if not runs and not problems:
        problems.append((None, {}, "grid", None, "gives no runs"))
    elif runs and cluster.cores is not None and cluster.cores < max(r.scene.numerics.np for r in runs):
        problems.append((None, {}, "cluster.cores", cluster.cores, "must be at least the np of every run"))
    if problems:
        raise StudyError(problems, source)
    return Study(name=name, path=path.resolve(), base=base_path, runs=tuple(runs), cluster=cluster,
                 duplicates=tuple(duplicates), calibration=calibration, repose=repose, report=report)


def _read_toml(path: Path, source: str) -> dict:
    try:
        return read_toml(path)
    except TomlFileProblem as e:
        raise StudyError([(None, {}, "file", source, e.rule)], source) from None


def _cluster_spec(raw, problems) -> ClusterSpec:
    if not isinstance(raw, dict):
        problems.append((None, {}, "[cluster]", raw, "must be a table"))
        return ClusterSpec()
    values = {}
    for key, value in raw.items():
        if key not in CLUSTER_RULES:
            problems.append((None, {}, f"cluster.{key}", value, f"unknown key; known: {', '.join(CLUSTER_RULES)}"))
            continue
        kind, check, rule = CLUSTER_RULES[key]
        if isinstance(value, bool) or not isinstance(value, kind) or not check(value):
            problems.append((None, {}, f"cluster.{key}", value, rule))
            continue
        values[key] = value
    return ClusterSpec(**values)


def flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """Dotted keys from nested TOML tables: `[grid.bulldozer] amplitude_m` is `"bulldozer.amplitude_m"`."""
    out = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _override_sets(grid, runs, problems, grid_first: bool = False) -> list[dict[str, Any]]:
    """[[runs]] x [grid], in file order (`grid_first`: [grid] x [[runs]], the k-th combination of
    every entry before the (k+1)-th of any); one empty set when neither is given (the base alone).
    A [[runs]] entry may give a [grid] key a list of its own, which replaces the grid's values for
    that entry (more seeds for one setting)."""
    grid = {} if grid is None else grid
    runs = [{}] if runs is None else runs
    if not isinstance(grid, dict):
        problems.append((None, {}, "[grid]", grid, "must be a table of dotted keys -> lists of values"))
        return []
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
        problems.append((None, {}, "[[runs]]", runs, "must be an array of tables of dotted keys -> values"))
        return []
    grid = flatten(grid)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            problems.append((None, {}, f"grid.{key}", values, "must be a non-empty list of values"))
    runs = [flatten(r) for r in runs]
    for i, r in enumerate(runs):
        for key in r:
            if key in grid and (not isinstance(r[key], list) or not r[key]):
                problems.append((None, {}, f"runs[{i}].{key}", r[key],
                                 "is also in [grid]: give a non-empty list, which replaces the grid's values for this entry"))
    if problems:
        return []
    per_entry = []
    for r in runs:
        own = {**grid, **{k: v for k, v in r.items() if k in grid}}
        fixed = {k: v for k, v in r.items() if k not in grid}
        per_entry.append([{**fixed, **dict(zip(own, combo))} for combo in itertools.product(*own.values())])
    if grid_first:
        return [sets[k] for k in range(max(map(len, per_entry))) for sets in per_entry if k < len(sets)]
    return [s for sets in per_entry for s in sets]


def _expand(base: dict, combos, cluster: ClusterSpec, problems) -> tuple[list[StudyRun], list[str]]:
    runs, seen, duplicates = [], {}, []
    start = apply_overrides(base, {"numerics.np": cluster.np}) if cluster.np is not None else base
    for overrides in combos:
        resolved = apply_overrides(start, overrides)
        try:
            scene = scene_from_dict(resolved)
        except SceneError as e:
            rid = run_id(overrides, _dict_hash(resolved))
            problems += [(rid, overrides, key, value, rule) for key, value, rule in e.problems]
            continue
        digest = scene_hash(scene)
        if digest in seen:
            duplicates.append(f"{_overrides_text(overrides)} = {seen[digest]}")
            continue
        rid = run_id(overrides, digest)
        seen[digest] = rid
        runs.append(StudyRun(id=rid, overrides=overrides, scene=scene))
    return runs, duplicates


def run_id(overrides: dict[str, Any], digest: str) -> str:
    """`amplitude_m=0.005_wall_friction_deg=10-<10 hex of the scene hash>`; `base-<hash>` without overrides."""
    parts = [f"{key.rsplit('.', 1)[-1]}={_short(value)}" for key, value in overrides.items()]
    prefix = re.sub(r"[^A-Za-z0-9._=+-]", "-", "_".join(parts))[:80] or "base"
    return f"{prefix}-{digest[:10]}"


def _short(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (int, str)):
        return str(value)
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def _dict_hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def _overrides_text(overrides: dict) -> str:
    return ", ".join(f"{k}={_short(v)}" for k, v in overrides.items()) or "base scene"


def parse_bytes(text: str) -> int | None:
    from dask.utils import parse_bytes

    try:
        return parse_bytes(text)
    except (ValueError, TypeError):
        return None


def walltime_s(text: str) -> int | None:
    m = re.fullmatch(r"(?:(\d+)-)?(\d+):(\d{2}):(\d{2})", text)
    if not m:
        return None
    days, h, mi, s = (int(g or 0) for g in m.groups())
    total = ((days * 24 + h) * 60 + mi) * 60 + s
    return total if total > 0 else None


def selected(study: Study, selections) -> Study:
    """The study restricted to the runs whose scene has every `KEY=VALUE` of `selections` (dotted
    keys as in a study file, values read as TOML: `model.seed=4`, `material.rolling_friction=0.9`,
    `bulldozer.rough_face=true`); the study itself when there are none."""
    wanted = []
    for text in selections or ():
        key, sep, value = text.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--only {text!r}: must be KEY=VALUE, e.g. model.seed=4")
        try:
            parsed = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value.strip()
        wanted.append((text, key.strip().split("."), parsed))
    if not wanted:
        return study

    def value_of(scene: dict, path, text):
        node = scene
        for part in path:
            if node is None:   # an optional table the scene has not (no lid): no value to match
                return None
            if not isinstance(node, dict) or part not in node:
                raise UsageError(f"--only {text!r}: {'.'.join(path)} names no field of the study's scenes")
            node = node[part]
        return node

    def keeps(run) -> bool:
        # every field, those a scene leaves unset (None) too: it has the field, just not that value
        scene = dataclasses.asdict(run.scene)
        return all(value_of(scene, path, text) == v for text, path, v in wanted)

    runs = tuple(r for r in study.runs if keeps(r))
    if not runs:
        raise UsageError(f"--only {' '.join(t for t, _, _ in wanted)}: selects none of the study's "
                         f"{len(study.runs)} runs")
    return dataclasses.replace(study, runs=runs, selected_from=tuple(sorted(study.run_ids)))
