"""Run a parameter study (a grid and/or list of scene overrides) on Dask, or print its summary."""
from __future__ import annotations

import dataclasses
import functools
import importlib.util
import shutil
import sys
from pathlib import Path

from ..errors import UsageError
from ..flows.postprocess import after_run
from ..flows.steady import run_as_asked
from ..runner import Profile
from ..study import (CLUSTER_KINDS, CLUSTER_RULES, DEFAULT_ROOT, load_study, run_study, selected,
                     summary_table)

SHOWN = ("status", "cycles_done", "eta_s", "wall_s", "particle_steps_per_s", "packing_reused")


def configure(p) -> None:
    sub = p.add_subparsers(dest="study_command", required=True, metavar="ACTION")
    run = sub.add_parser("run", help="run every run of the study not yet done",
                         description="Run every run of a study not yet done; finished runs are skipped.")
    run.add_argument("study", help="study file (TOML)")
    add_cluster_arguments(run)
    run.add_argument("--no-packing-cache", action="store_true", help="fill and settle the pile in every run")
    run.add_argument("--no-post", action="store_true", help="skip ingest and analysis after each run")
    add_only_argument(run)
    run.add_argument("--from-scratch", action="store_true",
                     help="start the unfinished runs again from the fill instead of resuming them (finished "
                          "runs are still skipped; with --only, just those)")
    run.add_argument("--dashboard", nargs="?", const=":8787", metavar="ADDR",
                     help="serve the Dask dashboard (default address :8787; needs bokeh: pip install bokeh)")
    status = sub.add_parser("status", help="print the summary table of a study",
                            description="Print one row per run of a study: overrides, status, wall time, metrics.")
    status.add_argument("study", help="study file (TOML)")
    status.add_argument("--runs", type=Path, default=DEFAULT_ROOT, help="where study folders go (default: runs)")
    status.add_argument("--metrics", default="", metavar="NAMES",
                        help="metrics to show, comma-separated (e.g. beta_deg,P_max_N), or 'all'")
    p.set_defaults(_main=main)


def add_only_argument(p) -> None:
    p.add_argument("--only", action="append", metavar="KEY=VALUE",
                   help="run only the runs whose scene has this value (repeatable, all must hold), "
                        "e.g. --only model.seed=4 --only material.rolling_friction=0.9")


def add_cluster_arguments(p) -> None:
    """--runs and where the runs go: a scheduler, or a cluster kind and its sizes."""
    p.add_argument("--runs", type=Path, default=DEFAULT_ROOT, help="where study folders go (default: runs)")
    add_where_arguments(p)


def add_where_arguments(p) -> None:
    """Where the runs go: a scheduler, or a cluster kind and its sizes."""
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDR", help="join a running Dask scheduler (tcp://host:port)")
    where.add_argument("--cluster", choices=CLUSTER_KINDS, help="local (default), or batch jobs on SLURM or PBS")
    p.add_argument("--workers", type=int, help="worker processes (local) or jobs (slurm, pbs)")
    p.add_argument("--cores", type=int, help="cores per worker (default: the np of the runs)")
    p.add_argument("--memory", help="memory per worker, e.g. 4GB")
    p.add_argument("--walltime", help="batch job walltime, HH:MM:SS")
    p.add_argument("--account", help="batch account")
    p.add_argument("--queue", help="batch queue or partition")


def with_cluster_options(study, args):
    """The study with the command line's cluster options applied, LIGGGHTS checked for a local run."""
    return dataclasses.replace(study, cluster=cluster_options(study.cluster, args, study.cores_per_run))


def main(args) -> int:
    study = load_study(args.study)
    if args.study_command == "status":
        print_table(summary_table(study, args.runs), args.metrics)
        return 0
    study = with_cluster_options(selected(study, args.only), args)
    for dup in study.duplicates:
        print(f"embankment study: same scene as an earlier run, left out: {dup}", file=sys.stderr)
    if args.dashboard and importlib.util.find_spec("bokeh") is None:
        raise UsageError(f"--dashboard {args.dashboard}: the Dask dashboard needs bokeh (pip install bokeh)")
    if args.dashboard and args.scheduler:
        raise UsageError(f"--dashboard with --scheduler {args.scheduler}: that scheduler serves its own dashboard")
    result = run_study(study, args.runs, scheduler=args.scheduler, reuse_packing=not args.no_packing_cache,
                       after=None if args.no_post else after_run, dashboard=args.dashboard,
                       runner=functools.partial(run_as_asked, from_scratch=True) if args.from_scratch else run_as_asked)
    table = result.table
    counts = table["status"].value_counts().to_dict()
    print(f"study folder: {study.directory(args.runs)}")
    print(f"{len(result.ran)} ran, {len(result.skipped)} already done; "
          + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    return 1 if result.failed or result.post_failed else 0


def cluster_options(spec, args, np: int):
    """Command-line options (`add_where_arguments`) over `spec`, the study file's [cluster];
    checked by the same rules (a UsageError naming each option, its value and its rule), and
    LIGGGHTS for runs of `np` ranks on this machine."""
    changes = {k: getattr(args, k) for k in ("workers", "cores", "memory", "walltime", "account", "queue")
               if getattr(args, k) is not None}
    if args.cluster:
        changes["kind"] = args.cluster
    problems = [f"--{'cluster' if k == 'kind' else k} = {v!r}: {CLUSTER_RULES[k][2]}" for k, v in changes.items()
                if not CLUSTER_RULES[k][1](v)]
    if not problems and args.cores is not None and args.cores < np:
        problems.append(f"--cores = {args.cores}: must be at least the np of every run ({np})")
    if problems:
        raise UsageError("; ".join(problems) + " (nothing was run)")
    spec = dataclasses.replace(spec, **changes)
    if spec.kind == "local" and not args.scheduler:
        Profile().command(np)  # LIGGGHTS missing: say so before starting workers
    return spec


def print_table(table, metrics: str = "") -> None:
    overrides = [c for c in table.columns if "." in c and not c.startswith("metrics.")]
    available = [c for c in table.columns if c.startswith("metrics.")]
    wanted = available if metrics == "all" else [f"metrics.{m}" for m in metrics.split(",") if m]
    unknown = [w.removeprefix("metrics.") for w in wanted if w not in available]
    shown = table[["run_id", *overrides, *SHOWN, *[w for w in wanted if w in available]]]
    width = shutil.get_terminal_size((160, 20)).columns
    print(shown.to_string(index=False, na_rep="-", line_width=width))
    counts = table["status"].value_counts().to_dict()
    print(f"\n{len(table)} runs: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    if available and not metrics:
        print(f"{len(available)} metrics (--metrics NAMES or all): "
              + ", ".join(c.removeprefix("metrics.") for c in available))
    if unknown:
        print(f"no such metrics: {', '.join(unknown)}")
    for _, row in table[table["reason"].notna() | table["post_error"].notna()].iterrows():
        why = row["reason"] if isinstance(row["reason"], str) else f"post-processing: {row['post_error']}"
        print(f"{row['run_id']} {row['status']}: {why}")
    for _, row in table[table["refused"].notna()].iterrows():
        print(f"{row['run_id']} not started again: {row['refused']}")
