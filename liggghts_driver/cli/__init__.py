"""The `embankment` command: one subcommand per module of this package, each with
`configure(parser)` and `main(args) -> int`, and one error boundary for all of them.

Exit codes: 0 done, 1 a run, a read or an analysis failed, 2 invalid input (scene, study,
option), 3 LIGGGHTS not installed, 130 interrupted.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from analysis.errors import AnalysisError, InvalidParameter

from ..errors import EmbankmentError, exit_code

# subcommand -> module of this package holding its `configure` and `main`
COMMANDS = ("run", "deck", "theory", "study", "ingest", "view", "analyze", "calibrate", "reproduce")
INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="embankment",
        description="Cyclic bulldozing of quasi-2D granular embankments with LIGGGHTS.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"{__name__}.{name}")
        doc = (module.__doc__ or "").strip().splitlines()
        p = sub.add_parser(name, help=doc[0] if doc else None, description=module.__doc__)
        module.configure(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except BaseException as exc:  # the one place where a failure becomes a message and a code
        message, code = describe(exc)
        if code is None:
            raise
        print(f"embankment {args.command}: {message}", file=sys.stderr)
        return code


def describe(exc: BaseException) -> tuple[str, int | None]:
    """The one-line message and exit code of a failure; code None for what is not ours to map
    (a bug: its traceback is the message)."""
    if isinstance(exc, EmbankmentError):
        return str(exc), exit_code(exc)
    if isinstance(exc, AnalysisError):
        return str(exc), 2 if isinstance(exc, InvalidParameter) or exc.option else 1
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", INTERRUPTED
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})", 2
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}", 1
    return str(exc), None
