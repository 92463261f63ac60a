"""Coulomb wedge prediction: failure angles, wall forces and the cyclic slope (Evesque 2005).

Forces are in units of rho g h0^2/2 per unit thickness; angles in degrees.
"""
from __future__ import annotations

import argparse
import json
import sys

from analysis.physics import coulomb
from analysis.physics.coulomb import predict

from ..errors import UsageError

OPTIONS = {"phi_w_deg": "--phi-w", "beta_deg": "--beta", "phi_deg": "--phi"}  # coulomb's names


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--phi", type=float, metavar="DEG", help="bulk friction angle phi, in (0, 90)")
    parser.add_argument("--phi-w", type=float, metavar="DEG", help="wall friction angle phi_w, in [0, 90)")
    parser.add_argument("--beta", type=float, default=0.0, metavar="DEG",
                        help="free-surface slope beta, |beta| < phi (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--figures", metavar="DIR",
                        help="write Figs. 5 and 6 (PNG) and Table 1 (CSV, Markdown) into DIR")


def _table(r: dict) -> str:
    lines = [f"Coulomb wedge, phi = {r['phi_deg']:g} deg, phi_w = {r['phi_w_deg']:g} deg "
             "(forces in rho g h0^2/2 per unit thickness)",
             f"{'':22}{'beta (deg)':>11}{'alpha (deg)':>13}{'P':>11}"]
    rows = [("passive (push)", r["beta_deg"], r["alpha_passive_deg"], r["P_passive"]),
            ("active (retain)", r["beta_deg"], r["alpha_active_deg"], r["P_active"])]
    if r["cyclic_reason"] is None:
        rows += [("cyclic, passive", r["beta_cyclic_deg"], r["alpha_cyclic_deg"], r["P_passive_cyclic"]),
                 ("cyclic, active", r["beta_cyclic_deg"], r["alpha_cyclic_deg"], r["P_active_cyclic"])]
    lines += [f"{name:22}{beta:11.2f}{alpha:13.2f}{p:11.4g}" for name, beta, alpha, p in rows]
    if r["cyclic_reason"] is not None:
        lines.append(f"cyclic: {r['cyclic_reason']}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    if (args.phi is None) != (args.phi_w is None) or (args.phi is None and args.figures is None):
        raise UsageError("give both --phi DEG and --phi-w DEG, or --figures DIR, or all three")
    result = None
    if args.phi is not None:
        try:
            result = predict(args.phi, args.phi_w, args.beta)
        except coulomb.InputError as exc:
            where = exc.parameter
            for name, option in OPTIONS.items():
                where = where.replace(name, option)
            raise UsageError(f"{where} = {exc.value!r}: {exc.rule}") from None
    if args.figures is not None:
        from analysis.views.theory import write_figures  # matplotlib only when figures are asked for

        for path in write_figures(args.figures):
            print(path, file=sys.stderr if args.json else sys.stdout)
    if result is not None:
        print(json.dumps(result, indent=2) if args.json else _table(result))
    return 0
