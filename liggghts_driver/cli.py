"""The `embankment` command: one subcommand per module, each with `configure(parser)` and
`main(args) -> int`."""
from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> module holding its `configure` and `main`
COMMANDS = {
    "run": "liggghts_driver.run_cli",
    "deck": "liggghts_driver.deck_cli",
    "theory": "analysis.theory_cli",
    "study": "liggghts_driver.study_cli",
    "ingest": "analysis.ingest_cli",
    "view": "analysis.view_cli",
    "analyze": "analysis.analyze_cli",
    "calibrate": "liggghts_driver.calibrate_cli",
    "reproduce": "liggghts_driver.reproduce_cli",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="embankment",
        description="Cyclic bulldozing of quasi-2D granular embankments with LIGGGHTS.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()
        p = sub.add_parser(name, help=doc[0] if doc else None, description=module.__doc__)
        module.configure(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args._main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
