"""LIGGGHTS dump files, frame by frame: `dump custom` text and the native binary layout.

Readers stream: memory holds a few frames (for text, rows are parsed in batches of about
`BATCH_BYTES`) whatever the file size. Frames come out with their atoms sorted by id, `id`,
`type` and the other integer columns as int64, every other column as float64. An incomplete
frame at the end of a file (a run still writing, or killed) is reported with a
`TruncatedFrameWarning` and skipped.

Text layout: per frame the items TIMESTEP, NUMBER OF ATOMS, BOX BOUNDS (``lo hi [tilt]`` on
three lines), ATOMS with the column names, then one line per atom, each value followed by a
space. Binary layout (native byte order, checked against /usr/bin/liggghts 3.8): per frame
int64 step, int64 natoms, int32 triclinic, int32 boundary[3][2] (0 p, 1 f, 2 s, 3 m), float64
xlo xhi ylo yhi zlo zhi, float64 xy xz yz if triclinic, int32 size_one (values per atom),
int32 nchunk (one per writing process), then per chunk an int32 count of float64 values and
those values, atom-major. A binary file does not name its columns.

The writers reproduce LIGGGHTS' formatting byte for byte (default `%d`/`%g`, or a
`dump_modify format` string); they make synthetic files for tests and benchmarks.
"""

from __future__ import annotations

import glob
import io
import re
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv

from ..errors import DumpFormatError

DEFAULT_COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius")
INTEGER_COLUMNS = frozenset({"id", "type", "mol", "proc", "procp1", "ix", "iy", "iz"})
BOUNDARY_CODES = "pfsm"  # LIGGGHTS' integer boundary flags 0..3

BATCH_BYTES = 4 << 20  # text rows parsed per call: enough to amortise the parser's call cost
READ_BYTES = 4 << 20
ARROW_BLOCK_BYTES = 1 << 20  # unit of work of the parser's threads

_BIN_HEAD = struct.Struct("<qqi6i6d")  # step natoms triclinic boundary[6] box[6]
_BIN_TILT = struct.Struct("<3d")
_BIN_SIZES = struct.Struct("<ii")  # size_one nchunk
_BIN_COUNT = struct.Struct("<i")
_TRAILING = "\x00trailing"  # the empty field after each line's last space
_FRAME_START = b"ITEM: TIMESTEP"


class TruncatedFrameWarning(UserWarning):
    """The last frame of a file is incomplete and was skipped."""


@dataclass(frozen=True)
class Frame:
    """One dump frame, atoms sorted by id (when there is an `id` column).

    box: (3, 2) array, lo and hi per axis in m (for a triclinic box, the bounds LIGGGHTS writes).
    boundary: LIGGGHTS' two-letter code per axis, e.g. ("ff", "ff", "ff").
    tilt: xy, xz, yz of a triclinic box, else None.
    table: every column as float64, side by side in the order of `columns`, when the frame
        has such an array at no cost (a binary dump's values, already in id order); it only
        makes `vectors` faster.
    """

    step: int
    box: np.ndarray
    columns: dict[str, np.ndarray]
    boundary: tuple[str, str, str] = ("ff", "ff", "ff")
    tilt: np.ndarray | None = None
    table: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def natoms(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def vectors(self, *names: str) -> np.ndarray:
        """Columns side by side in a new (natoms, len(names)) float64 array, e.g. x, y, z."""
        order = tuple(self.columns)
        if self.table is not None and names[0] in order:
            first = order.index(names[0])
            if order[first:first + len(names)] == names:
                # adjacent columns: each row's run of values copied as one item (numpy
                # copies a strided (natoms, 3) block value by value, slower than by columns)
                run = self.table[:, first:first + len(names)]
                return run.view(f"V{run.itemsize * len(names)}").copy().view(np.float64)
        out = np.empty((self.natoms, len(names)))
        for k, name in enumerate(names):
            out[:, k] = self.columns[name]
        return out


def dump_paths(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """The files of a dump: a path, a list of paths, or a glob pattern (LIGGGHTS' `*` for one
    file per frame), ordered by the numbers in their names (step 1000 after step 200)."""
    if isinstance(source, (list, tuple)):
        return [Path(p) for p in source]
    text = str(source)
    if not glob.has_magic(text):
        return [Path(text)]
    found = glob.glob(text)
    if not found:
        raise FileNotFoundError(f"{text}: no file matches this pattern")
    return sorted((Path(p) for p in found), key=_natural_key)


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def is_binary(path: str | Path) -> bool:
    """LIGGGHTS writes its binary layout when the file name ends in `.bin`."""
    return str(path).endswith(".bin")


def iter_frames(source, columns: Sequence[str] | None = None, start_step: int | None = None,
                threads: bool = True) -> Iterator[Frame]:
    """Frames of a text or binary dump (a file, a list of files, or a glob), in file order.

    columns: names of a binary dump's values per atom (default `DEFAULT_COLUMNS`); text files
        name their own.
    start_step: frames at an earlier step are skipped without being parsed.
    threads: let the text parser use every core.
    """
    for path in dump_paths(source):
        if is_binary(path):
            yield from iter_binary_frames(path, columns, start_step)
        else:
            yield from iter_text_frames(path, start_step, threads)


def _sort_by_id(path: Path, step: int, columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    ids = columns.get("id")
    if ids is None or len(ids) < 2:
        return columns
    if (ids[1:] > ids[:-1]).all():
        return columns
    order = np.argsort(ids, kind="stable")
    columns = {name: values[order] for name, values in columns.items()}
    repeated = np.flatnonzero(np.diff(columns["id"]) == 0)
    if repeated.size:
        raise DumpFormatError(f"{path}: frame at step {step} lists atom id "
                              f"{columns['id'][repeated[0]]} more than once")
    return columns


def _warn_truncated(path: Path, what: str) -> None:
    warnings.warn(f"{path}: the last frame ({what}) is incomplete and was skipped",
                  TruncatedFrameWarning, stacklevel=3)


# ---------------------------------------------------------------------------------------------
# text

@dataclass(frozen=True)
class _TextHeader:
    step: int
    natoms: int
    box: np.ndarray
    boundary: tuple[str, str, str]
    tilt: np.ndarray | None
    names: tuple[str, ...]
    widths: frozenset[int]  # fields per header line, split at single spaces


def iter_text_frames(path: str | Path, start_step: int | None = None,
                     threads: bool = True) -> Iterator[Frame]:
    """Frames of one `dump custom` text file."""
    path = Path(path)
    batch: list[_Span] = []
    for span in _scan_text(path, start_step):
        room = BATCH_BYTES - (batch[-1].end - batch[0].start) if batch else 0
        if batch and not batch[-1].continued_by(span, room):
            yield from _parse_batch(path, batch, threads)
            batch = []
        batch.append(span)
    if batch:
        yield from _parse_batch(path, batch, threads)


@dataclass(frozen=True, eq=False)
class _Span:
    """Where a frame lies in a read buffer: header from `head`, atom lines from `start` to
    `end`."""
    header: _TextHeader
    buf: bytes
    head: int
    start: int
    end: int

    def continued_by(self, other: _Span, room: int) -> bool:
        """Whether `other` directly follows in the same buffer, with the same columns, and
        fits in `room` bytes: then both parse in one call."""
        return (other.buf is self.buf and other.head == self.end and
                other.header.names == self.header.names and other.end - other.head <= room)

    def lines(self) -> int:
        return self.buf.count(b"\n", self.start, self.end)


def _scan_text(path: Path, start_step: int | None = None) -> Iterator[_Span]:
    """Each complete frame from `start_step` on, read in large blocks. Atom lines are counted
    only at the end of the file (to tell a truncated frame); elsewhere the parser's row count
    checks them."""
    with open(path, "rb") as fh:
        buf, pos, eof = b"", 0, False
        line_bytes = 0.0  # mean atom line length so far: where to look for the end of the rows
        while True:
            lead = buf[pos:pos + len(_FRAME_START)]
            if lead != _FRAME_START[:len(lead)]:
                where = "it does not start" if fh.tell() <= len(buf) and pos == 0 else \
                    f"the frame after byte {fh.tell() - len(buf) + pos} does not start"
                raise DumpFormatError(f"{path}: {where} with ITEM: TIMESTEP (is this a "
                                      f"LIGGGHTS `dump custom` text file?)")
            header, start = _frame_header(path, buf, pos)
            end = -1
            if header is not None:
                skipped = start_step is not None and header.step < start_step
                # a frame not parsed would not have its end checked: search it all
                end = _rows_end(buf, start, 0 if skipped else int(header.natoms * line_bytes * 0.8))
            if end < 0 and not eof:
                # read at least as much again, so a huge frame costs O(size), not O(size^2)
                chunk = fh.read(max(READ_BYTES, len(buf) - pos))
                eof = not chunk
                buf, pos = buf[pos:] + chunk, 0
                continue
            if header is None:
                if buf[pos:].strip():
                    _warn_truncated(path, "its header")
                return
            if end < 0:  # at the end of the file; a next frame may have begun its header
                end = buf.find(b"ITEM:", start)
            span = _Span(header, buf, pos, start, end if end >= 0 else len(buf))
            if end < 0:  # the last frame: complete only with all its lines, newline included
                lines = span.lines()
                if lines != header.natoms or (span.end > start and buf[span.end - 1] != 0x0A):
                    _warn_truncated(path, f"step {header.step}, {lines} of "
                                          f"{header.natoms} atom lines")
                    return
            elif header.natoms:
                line_bytes = (end - start) / header.natoms
            if start_step is None or header.step >= start_step:
                yield span
            pos = span.end


def _frame_header(path: Path, buf: bytes, pos: int) -> tuple[_TextHeader | None, int]:
    """The header of the frame at `pos` and where its atom lines start, or None if the
    buffer does not hold it all yet."""
    atoms = buf.find(b"ITEM: ATOMS", pos)
    line_end = buf.find(b"\n", atoms) if atoms >= 0 else -1
    if line_end < 0:
        return None, -1
    return _parse_text_header(path, buf[pos:line_end + 1]), line_end + 1


def _rows_end(buf: bytes, start: int, skip: int = 0) -> int:
    """Where the next frame starts after `start`, or -1. The search starts `skip` bytes on,
    sparing a scan of most rows; if that skipped a whole frame, the batch's row count comes
    out wrong and `_exact_spans` splits it again."""
    end = buf.find(_FRAME_START, start + skip) if skip > 0 else -1
    return end if end >= 0 else buf.find(_FRAME_START, start)


def _exact_spans(path: Path, batch: list[_Span]) -> list[_Span]:
    """The frames of a batch's bytes, found without skipping."""
    buf, pos, stop, spans = batch[0].buf, batch[0].head, batch[-1].end, []
    while pos < stop:
        header, start = _frame_header(path, buf, pos)
        end = _rows_end(buf, start)
        end = stop if end < 0 or end > stop else end
        spans.append(_Span(header, buf, pos, start, end))
        pos = end
    return spans


def _parse_text_header(path: Path, raw: bytes) -> _TextHeader:
    items: dict[str, tuple[str, list[str]]] = {}
    current = None
    for line in raw.decode("ascii", "replace").splitlines():
        if line.startswith("ITEM:"):
            label = line[5:].strip()
            for key in ("TIMESTEP", "NUMBER OF ATOMS", "BOX BOUNDS", "ATOMS"):
                if label == key or label.startswith(key + " "):
                    current = key
                    items[key] = (label[len(key):].strip(), [])
                    break
            else:
                current = None  # an item we do not use (TIME, UNITS)
        elif current is not None:
            items[current][1].append(line)
    missing = [k for k in ("TIMESTEP", "NUMBER OF ATOMS", "BOX BOUNDS", "ATOMS") if k not in items]
    if missing:
        raise DumpFormatError(f"{path}: a frame header lacks ITEM: {missing[0]} "
                              f"(is this a LIGGGHTS `dump custom` file?)")
    try:
        step = int(items["TIMESTEP"][1][0])
        natoms = int(items["NUMBER OF ATOMS"][1][0])
        flags, lines = items["BOX BOUNDS"]
        bounds = np.array([[float(v) for v in line.split()] for line in lines[:3]])
        codes = flags.split()
        tilted = codes[:3] == ["xy", "xz", "yz"]
        boundary = tuple(codes[3:] if tilted else codes) or ("ff", "ff", "ff")
        if bounds.shape != (3, 3 if tilted else 2) or len(boundary) != 3:
            raise ValueError("BOX BOUNDS")
    except (ValueError, IndexError) as exc:
        raise DumpFormatError(f"{path}: unreadable frame header ({exc}):\n"
                              f"{raw.decode('ascii', 'replace')}") from None
    names = _unique(items["ATOMS"][0].split())
    if not names:
        raise DumpFormatError(f"{path}: frame at step {step} names no atom columns")
    widths = frozenset(len(line.split(b" ")) for line in raw.splitlines())
    return _TextHeader(step, natoms, bounds[:, :2].copy(), boundary,
                       bounds[:, 2].copy() if tilted else None, names, widths)


def _unique(names: list[str]) -> tuple[str, ...]:
    """Repeated column names (`id type type x`) become type, type_2."""
    seen: dict[str, int] = {}
    out = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}_{seen[name]}")
    return tuple(out)


def _parse_batch(path: Path, batch: list[_Span], threads: bool) -> Iterator[Frame]:
    names = batch[0].header.names
    total = sum(span.header.natoms for span in batch)
    if total == 0:
        columns = {n: np.empty(0, np.int64 if n in INTEGER_COLUMNS else np.float64) for n in names}
    else:
        first = next(span for span in batch if span.header.natoms)
        sample = first.buf[first.start:first.buf.find(b"\n", first.start)]
        width = len(sample.rstrip(b"\r").split(b" "))
        if any(width in span.header.widths for span in batch):  # a header line would pass
            region = b"".join(memoryview(span.buf)[span.start:span.end] for span in batch)
        else:  # rows and the header lines between them, without a copy
            region = memoryview(first.buf)[batch[0].start:batch[-1].end]
        columns = _arrow_columns(region, sample, names, total, threads)
        if columns is None:
            batch, columns = _careful_columns(path, batch, threads)
    _check_finite_text(path, batch, columns)
    offset = 0
    for span in batch:
        h = span.header
        part = {n: v[offset:offset + h.natoms] for n, v in columns.items()}
        offset += h.natoms
        yield Frame(h.step, h.box, _sort_by_id(path, h.step, part), h.boundary, h.tilt)


def _check_finite_text(path: Path, batch: list[_Span], columns: dict[str, np.ndarray]) -> None:
    """NaN or inf in a frame (a run that blew up, a damaged file) is refused, naming its line."""
    bad = [np.flatnonzero(~np.isfinite(v)) for n, v in columns.items() if v.dtype.kind == "f"]
    bad = [b[0] for b in bad if b.size]
    if not bad:
        return
    row = min(bad)
    for span in batch:
        if row < span.header.natoms:
            raise DumpFormatError(_bad_line_message(path, span.header.step, "a value that is not "
                                                    "finite (nan or inf)", row))
        row -= span.header.natoms


def _bad_line_message(path: Path, steps, what: str, row: int | None = None,
                      names: tuple[str, ...] | None = None) -> str:
    """`what`, at the file line where it is: the atom line `row` of the frame at `steps` (one
    step), or (given `names`) the first atom line of those frames not holding one finite number
    per column."""
    steps = {steps} if isinstance(steps, int) else set(steps)
    number, step, text = _find_line(path, steps, row, names)
    if number is None:
        return f"{path}: frame at step {min(steps)}: {what}"
    return f"{path}: frame at step {step}, line {number} ({text.strip()[:80]!r}): {what}"


def _find_line(path: Path, steps: set[int], row: int | None, names):
    """A second, line by line, pass over the file, only to name the line of an error."""
    with open(path, "rb") as fh:
        current, section, k = None, None, -1  # the frame's step, the item being read, atom line
        for number, raw in enumerate(fh, 1):
            if raw.startswith(b"ITEM:"):
                section = "step" if raw.startswith(_FRAME_START) else \
                    "atoms" if raw.startswith(b"ITEM: ATOMS") else "other"
                k = -1
                continue
            if section == "step":
                text = raw.strip()
                current = int(text) if text.lstrip(b"-").isdigit() else None
                section = "other"
                continue
            if section != "atoms" or current not in steps:
                continue
            k += 1
            if (row is not None and k == row) or (names is not None and not _numbers_line(raw, len(names))):
                return number, current, raw.decode("ascii", "replace")
    return None, None, ""


def _numbers_line(raw: bytes, width: int) -> bool:
    fields = raw.split()
    if len(fields) != width:
        return False
    try:
        return all(np.isfinite(float(v)) for v in fields)
    except ValueError:
        return False


def _skip_row(row) -> str:
    return "skip"


def _arrow_columns(region, sample: bytes, names: tuple[str, ...], total: int,
                   threads: bool) -> dict[str, np.ndarray] | None:
    """Fast path, for values separated by single spaces as LIGGGHTS writes them: the frames'
    rows and the header lines between them in one call, header lines skipped as rows of the
    wrong width. None when anything differs from that, or the row count is not `total`."""
    sample = sample.rstrip(b"\r")
    trailing = sample.endswith(b" ")
    if sample.startswith(b" ") or len(sample.split(b" ")) != len(names) + trailing:
        return None
    types = {n: pa.int64() if n in INTEGER_COLUMNS else pa.float64() for n in names}
    if trailing:
        types[_TRAILING] = pa.null()  # anything but an empty field there fails the parse
    try:
        table = pacsv.read_csv(
            pa.py_buffer(region),
            read_options=pacsv.ReadOptions(column_names=list(types), use_threads=threads,
                                           block_size=ARROW_BLOCK_BYTES),
            parse_options=pacsv.ParseOptions(delimiter=" ", quote_char=False,
                                             invalid_row_handler=_skip_row),
            convert_options=pacsv.ConvertOptions(column_types=types, null_values=[""],
                                                 include_columns=list(names)))
    except pa.ArrowInvalid:
        return None
    if table.num_rows != total or any(table.column(n).null_count for n in names):
        return None
    return {n: table.column(n).to_numpy() for n in names}


def _careful_columns(path: Path, batch: list[_Span], threads: bool):
    """Slow path: the batch split again without skipping, every frame's lines counted, then
    parsed from its rows alone, with any whitespace if need be."""
    batch = _exact_spans(path, batch)
    for span in batch:
        lines = span.lines()
        if lines != span.header.natoms:
            names = span.header.names
            raise DumpFormatError(_bad_line_message(
                path, span.header.step, f"{lines} atom lines where its header says "
                f"{span.header.natoms}", None, names))
        if span.header.names != batch[0].header.names:
            raise DumpFormatError(f"{path}: frame at step {span.header.step} changes columns")
    names = batch[0].header.names
    rows = b"".join(memoryview(span.buf)[span.start:span.end] for span in batch)
    total = sum(span.header.natoms for span in batch)
    first = next(span for span in batch if span.header.natoms)
    sample = first.buf[first.start:first.buf.find(b"\n", first.start)]
    columns = _arrow_columns(rows, sample, names, total, threads)
    return batch, columns if columns is not None else _pandas_columns(path, batch, rows, names)


def _pandas_columns(path: Path, batch: list[_Span], data: bytes,
                    names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Any whitespace, any number format."""
    steps = f"{batch[0].header.step}..{batch[-1].header.step}"
    in_batch = [span.header.step for span in batch]
    expected = sum(span.header.natoms for span in batch)
    if len(data.split()) != expected * len(names):
        raise DumpFormatError(_bad_line_message(
            path, in_batch, f"atom lines that do not hold {len(names)} values each "
            f"({' '.join(names)})", None, names))
    try:
        table = pd.read_csv(io.BytesIO(data), sep=r"\s+", header=None, names=list(names),
                            dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError) as exc:
        raise DumpFormatError(_bad_line_message(
            path, in_batch, f"atom lines that are not numbers ({exc})", None,
            names)) from None
    columns = {}
    for name in names:
        values = table[name].to_numpy()
        if name in INTEGER_COLUMNS:
            as_int = values.astype(np.int64)
            if not np.array_equal(as_int, values):
                raise DumpFormatError(f"{path}: column {name} of steps {steps} holds "
                                      f"non-integer values")
            values = as_int
        columns[name] = values
    return columns


# ---------------------------------------------------------------------------------------------
# binary

def iter_binary_frames(path: str | Path, columns: Sequence[str] | None = None,
                       start_step: int | None = None) -> Iterator[Frame]:
    """Frames of one LIGGGHTS binary dump (`.bin`); `columns` names the values per atom
    (default `DEFAULT_COLUMNS`), as the file does not."""
    path = Path(path)
    size = path.stat().st_size
    names: tuple[str, ...] = ()
    with open(path, "rb") as fh:
        while True:
            raw = fh.read(_BIN_HEAD.size)
            if not raw:
                return
            if len(raw) < _BIN_HEAD.size:
                return _warn_truncated(path, "its header")
            step, natoms, triclinic, *rest = _BIN_HEAD.unpack(raw)
            flags, box = rest[:6], rest[6:]
            if natoms < 0 or triclinic not in (0, 1) or min(flags) < 0 or max(flags) > 3:
                raise DumpFormatError(f"{path}: offset {fh.tell() - len(raw)} does not start "
                                      f"a LIGGGHTS binary dump frame")
            tilt = None
            if triclinic:
                raw = fh.read(_BIN_TILT.size)
                if len(raw) < _BIN_TILT.size:
                    return _warn_truncated(path, f"step {step}")
                tilt = np.array(_BIN_TILT.unpack(raw))
            raw = fh.read(_BIN_SIZES.size)
            if len(raw) < _BIN_SIZES.size:
                return _warn_truncated(path, f"step {step}")
            size_one, nchunk = _BIN_SIZES.unpack(raw)
            if len(names) != size_one:
                names = _binary_names(path, columns, size_one)
            if nchunk < 0:
                raise DumpFormatError(f"{path}: frame at step {step} has {nchunk} chunks")
            total = natoms * size_one
            skip = start_step is not None and step < start_step
            values = None if skip else np.empty(total, np.float64)
            filled = 0
            for _ in range(nchunk):
                raw = fh.read(_BIN_COUNT.size)
                if len(raw) < _BIN_COUNT.size:
                    return _warn_truncated(path, f"step {step}")
                (n,) = _BIN_COUNT.unpack(raw)
                if n < 0 or filled + n > total:
                    raise DumpFormatError(f"{path}: frame at step {step} has a chunk of {n} "
                                          f"values, more than its {natoms} atoms hold")
                if skip:
                    fh.seek(8 * n, io.SEEK_CUR)
                    got = 8 * n if fh.tell() <= size else 0
                else:
                    got = fh.readinto(memoryview(values[filled:filled + n]).cast("B"))
                if got < 8 * n:
                    return _warn_truncated(path, f"step {step}")
                filled += n
            if filled != total:
                raise DumpFormatError(f"{path}: frame at step {step} holds {filled} values, "
                                      f"{natoms} atoms x {size_one} expected")
            if skip:
                continue
            table = values.reshape(natoms, size_one)
            _check_binary(path, step, names, table, fh.tell() - 8 * total)
            cols = {n: table[:, j].astype(np.int64) if n in INTEGER_COLUMNS else table[:, j]
                    for j, n in enumerate(names)}
            boundary = tuple(BOUNDARY_CODES[flags[2 * k]] + BOUNDARY_CODES[flags[2 * k + 1]]
                             for k in range(3))
            ordered = _sort_by_id(path, step, cols)
            yield Frame(step, np.array(box).reshape(3, 2), ordered, boundary, tilt,
                        table if ordered is cols else None)


def _check_binary(path: Path, step: int, names: tuple[str, ...], table: np.ndarray,
                  offset: int) -> None:
    """Values a LIGGGHTS binary dump cannot hold in these columns: a non-finite value, or a
    fraction in an integer column (the columns named in another order than the dump's)."""
    for j, name in enumerate(names):
        values = table[:, j]
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DumpFormatError(f"{path}: frame at step {step}, atom row {bad[0]} (values from "
                                  f"byte {offset}): {name} = {values[bad[0]]}, not finite")
        if name in INTEGER_COLUMNS:
            bad = np.flatnonzero((values != np.round(values)) | ((values < 1) if name == "id" else False))
            if bad.size:
                raise DumpFormatError(
                    f"{path}: frame at step {step}: column {name} holds {values[bad[0]]:g}, not "
                    f"{'an atom id' if name == 'id' else 'an integer'}: the columns given "
                    f"({' '.join(names)}) are not in the dump's order; pass them as the deck's "
                    "dump command lists them")


def _binary_names(path: Path, columns: Sequence[str] | None, size_one: int) -> tuple[str, ...]:
    names = tuple(columns) if columns is not None else DEFAULT_COLUMNS
    if len(names) != size_one:
        given = "the given" if columns is not None else "the default"
        raise DumpFormatError(f"{path}: {size_one} values per atom, but {given} columns are "
                              f"{len(names)} ({' '.join(names)}); pass the dump's column names")
    return _unique(list(names))


# ---------------------------------------------------------------------------------------------
# writers (LIGGGHTS' formatting, for synthetic files)

def write_text_frame(fh: BinaryIO, frame: Frame, names: Sequence[str] | None = None,
                     fmt: str | None = None) -> None:
    """Append `frame` as LIGGGHTS' `dump custom` writes it; `fmt` is a `dump_modify format`
    string (default: %d for integer columns, %g for the others)."""
    names = tuple(names or frame.columns)
    if fmt is None:
        fmt = " ".join("%d" if n in INTEGER_COLUMNS else "%g" for n in names)
    if frame.tilt is None:
        flags, bounds = " ".join(frame.boundary), ["%g %g\n" % tuple(b) for b in frame.box]
    else:
        flags = "xy xz yz " + " ".join(frame.boundary)
        bounds = ["%g %g %g\n" % (*b, t) for b, t in zip(frame.box, frame.tilt)]
    head = (f"ITEM: TIMESTEP\n{frame.step}\nITEM: NUMBER OF ATOMS\n{frame.natoms}\n"
            f"ITEM: BOX BOUNDS {flags}\n{''.join(bounds)}ITEM: ATOMS {' '.join(names)} \n")
    line = fmt + " \n"
    rows = zip(*(frame.columns[n].tolist() for n in names))
    fh.write(head.encode() + "".join(map(line.__mod__, rows)).encode())


def write_binary_frame(fh: BinaryIO, frame: Frame, names: Sequence[str] | None = None,
                       nchunk: int = 1) -> None:
    """Append `frame` as LIGGGHTS writes a `.bin` dump from `nchunk` processes."""
    names = tuple(names or frame.columns)
    flags = [BOUNDARY_CODES.index(c) for code in frame.boundary for c in code]
    head = _BIN_HEAD.pack(frame.step, frame.natoms, frame.tilt is not None, *flags,
                          *np.asarray(frame.box, np.float64).ravel().tolist())
    values = np.stack([frame.columns[n] for n in names], axis=1).astype("<f8") \
        if frame.natoms else np.empty((0, len(names)), "<f8")
    parts = [head]
    if frame.tilt is not None:
        parts.append(_BIN_TILT.pack(*np.asarray(frame.tilt, np.float64).tolist()))
    parts.append(_BIN_SIZES.pack(len(names), nchunk))
    for chunk in np.array_split(values, nchunk):
        parts += [_BIN_COUNT.pack(chunk.size), chunk.tobytes()]
    fh.write(b"".join(parts))
