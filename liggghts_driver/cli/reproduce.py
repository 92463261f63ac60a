"""Reproduce the paper by simulation: run a reproduction study on Dask and write its report.

    embankment reproduce --scale small            # liggghts_driver/flows/studies/small.toml -> docs/reproduction-small.md
    embankment reproduce --scale campaign         # the campaign that answers the paper's questions -> docs/reproduction.md
    embankment reproduce --scale paper --cluster slurm --workers 20 --walltime 2-00:00:00
    embankment reproduce --study my-reproduction.toml --report out/report.md

Finished runs are kept and skipped: run it again to go on, or with --no-run to rewrite the
report from what has finished.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import EmbankmentError
from ..flows.reproduce import SCALES, reproduce, study_file
from ..study import load_study
from .study import add_cluster_arguments, add_only_argument, with_cluster_options


def configure(p) -> None:
    which = p.add_mutually_exclusive_group()
    which.add_argument("--scale", choices=SCALES, default="small",
                       help="small: a few hundred grains, under an hour on 2 cores (default); "
                            "campaign: the runs that answer the paper's open questions (about 15 "
                            "core-hours, docs/reproduction.md); paper: the paper's geometry, sized for a cluster")
    which.add_argument("--study", type=Path, help="a reproduction study file of your own instead")
    p.add_argument("--report", type=Path, default=None,
                   help="the Markdown report; figures go to figures/<report name>/ beside it "
                        "(default: the study file's `report`, else docs/<study name>.md)")
    p.add_argument("--no-run", action="store_true", help="only measure finished runs and write the report")
    add_only_argument(p)
    add_cluster_arguments(p)


def main(args) -> int:
    study = load_study(args.study or study_file(args.scale))
    if not args.no_run:
        study = with_cluster_options(study, args)
    try:
        report = reproduce(study, args.runs, args.report, scheduler=args.scheduler, run=not args.no_run,
                           only=args.only)
    except ValueError as e:  # nothing finished to report on
        raise EmbankmentError(str(e)) from None
    print(f"report: {report}")
    return 0
