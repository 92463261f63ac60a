"""The `embankment` command: one subcommand per module of this package, each with
`configure(parser)` and `main(args) -> int`, and one error boundary for all of them.

Exit codes: 0 done, 1 a run, a read, a write or an analysis failed (a full disk, a read-only
folder, a run folder locked by a live run), 2 invalid input (scene, study, option, a path that
names a file where a folder is wanted), 3 LIGGGHTS not installed, 130 interrupted (Ctrl-C,
SIGTERM).
"""
from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import sys
import threading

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
    # errors raised in finalisers while the command runs (Cython's finalisers print theirs
    # through sys.excepthook as well)
    ignored: list = []
    hook, sys.unraisablehook = sys.unraisablehook, ignored.append
    excepthook, sys.excepthook = sys.excepthook, lambda *exc_info: ignored.append(None)
    term = _sigterm_as_interrupt()
    try:
        with term:
            code = int(args._main(args) or 0)
        if term.received:  # raised where it could not stop the command (inside a finaliser)
            raise _Terminated
        for unraisable in ignored:  # a success: they may matter
            if unraisable is not None:
                hook(unraisable)
        return code
    except BaseException as exc:  # the one place where a failure becomes a message and a code
        if term.received and not isinstance(exc, _Terminated):
            # raised inside a library's callback (h5py's type conversion), SIGTERM surfaces as the
            # error the library made of it: the command was still terminated
            exc = _Terminated()
        message, code = describe(exc)
        if code is None:
            raise
        # the one line says what failed; the finalisers' errors are its echoes (HDF5 objects of
        # a file whose writes failed)
        print(f"embankment {args.command}: {message}", file=sys.stderr)
        if argv is None and isinstance(exc, OSError):
            # the program itself: end without the HDF5 library's shutdown, which can crash
            # (SIGSEGV) on a file whose writes failed on a full disk
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        return code
    finally:
        sys.unraisablehook, sys.excepthook = hook, excepthook


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is so that writers clean up as after Ctrl-C."""


class _sigterm_as_interrupt:
    received = False

    def __enter__(self):
        self.previous, self.received = None, False
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGTERM, self._raise)
        return self

    def _raise(self, signum, frame):
        self.received = True
        raise _Terminated

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)


# what to do about an OS error, by errno
_OS_HINTS = {
    errno.ENOSPC: "the disk is full: free space and run again; what was written before is kept",
    errno.EDQUOT: "the disk quota is exceeded: free space and run again; what was written before is kept",
    errno.EROFS: "the file system is read-only: choose another folder",
    errno.EACCES: "no permission to write there: choose another folder",
    errno.EPERM: "not permitted: choose another folder",
    errno.ENOTDIR: "a path names a file where a folder is wanted",
    errno.EISDIR: "a path names a folder where a file is wanted",
    errno.EEXIST: "a file of that name is in the way",
}
_INPUT_ERRNOS = (errno.ENOTDIR, errno.EISDIR, errno.EEXIST)


def describe(exc: BaseException) -> tuple[str, int | None]:
    """The one-line message and exit code of a failure; code None for what is not ours to map
    (a bug: its traceback is the message)."""
    if isinstance(exc, EmbankmentError):
        return str(exc), exit_code(exc)
    if isinstance(exc, AnalysisError):
        return str(exc), 2 if isinstance(exc, InvalidParameter) or exc.option else 1
    if isinstance(exc, _Terminated):
        return "terminated (SIGTERM)", INTERRUPTED
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", INTERRUPTED
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})", 2
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        hint = _OS_HINTS.get(exc.errno)
        text = " ".join(f"{where}{exc.strerror or exc}".split()) + (f" ({hint})" if hint else "")
        return text, 2 if exc.errno in _INPUT_ERRNOS else 1
    if isinstance(exc, MemoryError):
        return "out of memory", 1
    return str(exc), None
