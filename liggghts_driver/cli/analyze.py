"""Analyse a run into its HDF5 file: mean flow, diffusion, free surface, failure angles, wall force.

    embankment analyze RUN_DIR_OR_H5 [--frames-per-cycle K] [--json] [--figures DIR]

A run folder is ingested first if it has no HDF5 file yet. The results go under /analysis of the
file (replacing an older analysis); the metrics are printed, as one JSON object with --json.
"""
from __future__ import annotations

import json
import sys
import warnings

from analysis.compute import analyze
from analysis.errors import AnalysisError

from ..errors import UsageError
from ..flows.postprocess import run_file

OPTIONS = {"frames_per_cycle": "--frames-per-cycle", "bin_size_m": "--bin-size",
           "max_lag": "--max-lag", "stress_cell_diameters": "--stress-cell",
           "stress_width_diameters": "--stress-width"}


def configure(p) -> None:
    p.add_argument("source", metavar="RUN_DIR_OR_H5",
                   help="run folder (made by `embankment run`) or HDF5 file (made by "
                        "`embankment ingest`)")
    p.add_argument("--frames-per-cycle", type=int, metavar="K",
                   help="frames per cycle, frame 0 at phase 0 (needed when the file does not "
                        "say; 2 for frames at both extremes)")
    p.add_argument("--bin-size", type=float, metavar="M",
                   help="grid spacing of the mean field in m (default 2.5 grain diameters)")
    p.add_argument("--max-lag", type=int, metavar="CYCLES",
                   help="largest MSD lag in cycles (default min(20, cycles / 2))")
    p.add_argument("--stress-cell", type=float, metavar="D",
                   help="cell of the coarse-grained stress, in grain diameters (default 0.5; runs "
                        "with contacts)")
    p.add_argument("--stress-width", type=float, metavar="D",
                   help="kernel width (standard deviation) of the coarse-graining, in grain "
                        "diameters (default 1)")
    p.add_argument("--figures", metavar="DIR", help="write the PNG figures into DIR")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")


def main(args) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            metrics = analyze(run_file(args.source), frames_per_cycle=args.frames_per_cycle,
                              figures_dir=args.figures, bin_size_m=args.bin_size,
                              max_lag=args.max_lag, **_stress_options(args))
        except AnalysisError as exc:  # the analysis' parameter names, as options
            message = str(exc)
            for name, option in OPTIONS.items():
                message = message.replace(f"{name} =", f"{option} =")
            raise AnalysisError(message, exc.option) from None
        finally:
            for w in caught:
                print(f"embankment analyze: warning: {w.message}", file=sys.stderr)
    for note in metrics.get("warnings", []):
        print(f"embankment analyze: warning: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(metrics, indent=2))
    else:
        print(_table(metrics))
    return 0


def _fmt(value, spec=".4g", scale=1.0) -> str:
    return "-" if value is None else format(value * scale, spec)


def _table(m: dict) -> str:
    lines = [
        f"{m['path']}: {m['n_grains']} grains, {m['n_cycles']} cycles, "
        f"{m['frames_per_cycle']} frames per cycle",
        f"  mean speed          {_fmt(m['mean_speed'], '.3g', 1e3)} mm/cycle "
        f"(divergence ratio {_fmt(m['divergence_ratio'], '.2f')})",
        f"  D_xx, D_zz          {_fmt(m['D_xx'], '.3g')} +/- {_fmt(m['D_xx_err'], '.2g')}, "
        f"{_fmt(m['D_zz'], '.3g')} +/- {_fmt(m['D_zz_err'], '.2g')} m^2/cycle",
        f"  beta                {_fmt(m['beta_deg'], '.1f')} deg pulled back, "
        f"{_fmt(m['beta_pushed_deg'], '.1f')} deg pushed (cyclic theory "
        f"{_fmt(m['beta_cyclic_deg'], '.1f')})",
        f"  alpha               {_fmt(m['alpha_push_deg'], '.1f')} deg push, "
        f"{_fmt(m['alpha_pull_deg'], '.1f')} deg pull (cyclic theory "
        f"{_fmt(m['alpha_cyclic_deg'], '.1f')}); from the shear strain "
        f"{_fmt(m.get('alpha_strain_push_deg'), '.1f')}, {_fmt(m.get('alpha_strain_pull_deg'), '.1f')}",
        f"  P max, min          {_fmt(m['P_max_N'], '.4g')}, {_fmt(m['P_min_N'], '.4g')} N "
        f"({_fmt(m['P_max_rel'], '.3g')}, {_fmt(m['P_min_rel'], '.3g')} rho g h0^2 L/2; "
        f"cyclic theory {_fmt(m['P_passive_cyclic_N'], '.4g')}, "
        f"{_fmt(m['P_active_cyclic_N'], '.4g')} N)",
    ]
    for path in m.get("figures", []):
        lines.append(f"  figure              {path}")
    return "\n".join(lines)


def _stress_options(args) -> dict:
    given = {"stress_cell_diameters": args.stress_cell, "stress_width_diameters": args.stress_width}
    for key, value in given.items():
        if value is not None and not 0 < value < 100:
            raise UsageError(f"{OPTIONS[key]} = {value!r}: must be a number of grain diameters "
                             "within (0, 100)")
    return {k: v for k, v in given.items() if v is not None}
