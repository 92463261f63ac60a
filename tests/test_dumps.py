"""LIGGGHTS dump readers: synthetic files with the quirks of real ones, and real LIGGGHTS output."""
from __future__ import annotations

import io
import shutil
import subprocess
import tracemalloc
import warnings

import numpy as np
import pytest

from analysis.io import dumps
from analysis.io.dumps import DumpFormatError, Frame, TruncatedFrameWarning

BOX = np.array([[0.0, 0.3], [0.0, 0.004], [0.0, 0.2]])
PROJECT_FORMAT = "%d %d %.10e %.10e %.10e %.10e %.10e %.10e %.10e"  # the decks' dump_modify format


def make_frame(step, n=50, seed=0, columns=dumps.DEFAULT_COLUMNS, shuffle=True):
    rng = np.random.default_rng(seed + step)
    ids = np.arange(1, n + 1)
    values = {"id": ids, "type": rng.integers(1, 3, n), "radius": rng.uniform(1e-3, 2e-3, n)}
    for name in columns:
        values.setdefault(name, rng.normal(0.0, 0.1, n))
    order = rng.permutation(n) if shuffle else np.arange(n)
    return Frame(step, BOX.copy(), {c: values[c][order] for c in columns})


def write_text(path, frames, fmt=None):
    with open(path, "wb") as fh:
        for f in frames:
            dumps.write_text_frame(fh, f, fmt=fmt)


def write_binary(path, frames, nchunk=1):
    with open(path, "wb") as fh:
        for f in frames:
            dumps.write_binary_frame(fh, f, nchunk=nchunk)


def assert_sorted_equal(frame, expected, rtol=1e-5):
    order = np.argsort(expected.columns["id"])
    assert frame.step == expected.step
    assert list(frame.columns) == list(expected.columns)
    for name, values in expected.columns.items():
        np.testing.assert_allclose(frame.columns[name], values[order], rtol=rtol, atol=0)


# -------------------------------------------------------------------------------------------
# synthetic text

def test_text_atoms_come_sorted_by_id_with_integer_ids_and_types(tmp_path):
    frames = [make_frame(s) for s in (0, 100, 200)]
    write_text(tmp_path / "d.dump", frames)
    got = list(dumps.iter_frames(tmp_path / "d.dump"))
    assert [f.step for f in got] == [0, 100, 200]
    for f, e in zip(got, frames):
        assert_sorted_equal(f, e)
        assert f.columns["id"].dtype == np.int64 and f.columns["type"].dtype == np.int64
        assert f.columns["x"].dtype == np.float64
        np.testing.assert_array_equal(f.box, BOX)
        assert f.boundary == ("ff", "ff", "ff")


def test_text_columns_in_any_order_are_read_by_name(tmp_path):
    cols = ("vx", "radius", "z", "id", "y", "type", "x")
    frames = [make_frame(s, columns=cols) for s in (0, 10)]
    write_text(tmp_path / "d.dump", frames)
    got = list(dumps.iter_frames(tmp_path / "d.dump"))
    assert list(got[0].columns) == list(cols)
    for f, e in zip(got, frames):
        assert_sorted_equal(f, e)


@pytest.mark.parametrize("cols", [("id", "type", "x", "y", "z"), ("id", "x", "z"), ("id",)])
def test_narrow_dumps_whose_header_lines_look_like_rows_parse(tmp_path, cols):
    frames = [make_frame(s, columns=cols) for s in (0, 1, 2)]
    write_text(tmp_path / "d.dump", frames)
    for f, e in zip(dumps.iter_frames(tmp_path / "d.dump"), frames, strict=True):
        assert_sorted_equal(f, e)


def test_full_precision_format_reads_back_within_its_digits(tmp_path):
    frames = [make_frame(s) for s in (0, 10)]
    write_text(tmp_path / "d.dump", frames, fmt=PROJECT_FORMAT)
    for f, e in zip(dumps.iter_frames(tmp_path / "d.dump"), frames):
        assert_sorted_equal(f, e, rtol=1e-10)


def test_one_file_per_frame_glob_is_ordered_by_step(tmp_path):
    frames = [make_frame(s) for s in (0, 200, 1000, 30)]
    for f in frames:
        write_text(tmp_path / f"frame_{f.step}.dump", [f])
    got = list(dumps.iter_frames(str(tmp_path / "frame_*.dump")))
    assert [f.step for f in got] == [0, 30, 200, 1000]


def test_missing_glob_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="no file matches"):
        list(dumps.iter_frames(str(tmp_path / "nothing_*.dump")))


def test_lines_without_trailing_space_or_with_irregular_whitespace_parse_the_same(tmp_path):
    frames = [make_frame(s) for s in (0, 5)]
    write_text(tmp_path / "d.dump", frames)
    text = (tmp_path / "d.dump").read_text()
    (tmp_path / "no_trailing.dump").write_text(text.replace(" \n", "\n"))
    (tmp_path / "padded.dump").write_text(
        "".join(("  " + line.replace(" ", " \t ") if line[:1].isdigit() or line[:1] == "-"
                 else line) + "\n" for line in text.splitlines()))
    reference = list(dumps.iter_frames(tmp_path / "d.dump"))
    for name in ("no_trailing.dump", "padded.dump"):
        for f, e in zip(dumps.iter_frames(tmp_path / name), reference):
            for c in e.columns:
                np.testing.assert_array_equal(f.columns[c], e.columns[c])


def test_truncated_last_text_frame_is_reported_and_skipped(tmp_path):
    frames = [make_frame(s) for s in (0, 1, 2)]
    write_text(tmp_path / "d.dump", frames)
    raw = (tmp_path / "d.dump").read_bytes()
    last = raw.rfind(b"ITEM: TIMESTEP")
    for cut in (len(raw) - 7, len(raw) - 1, last + 40, last + 5):  # mid-row, mid-header
        (tmp_path / "cut.dump").write_bytes(raw[:cut])
        with pytest.warns(TruncatedFrameWarning, match="cut.dump"):
            got = list(dumps.iter_frames(tmp_path / "cut.dump"))
        assert [f.step for f in got] == [0, 1]


def test_frame_with_missing_rows_before_the_end_raises(tmp_path):
    frames = [make_frame(s) for s in (0, 1, 2)]
    write_text(tmp_path / "d.dump", frames)
    lines = (tmp_path / "d.dump").read_text().splitlines(keepends=True)
    del lines[12]  # an atom line of the first frame
    (tmp_path / "bad.dump").write_text("".join(lines))
    with pytest.raises(DumpFormatError, match=r"bad.dump.*step 0.*49 atom lines"):
        list(dumps.iter_frames(tmp_path / "bad.dump"))


def test_repeated_ids_raise(tmp_path):
    frame = make_frame(0)
    frame.columns["id"][3] = frame.columns["id"][4]
    write_text(tmp_path / "d.dump", [frame])
    with pytest.raises(DumpFormatError, match="more than once"):
        list(dumps.iter_frames(tmp_path / "d.dump"))


def test_a_file_that_is_not_a_dump_raises(tmp_path):
    (tmp_path / "notes.txt").write_text("hello\nworld\n")
    with pytest.raises(DumpFormatError, match="notes.txt"):
        list(dumps.iter_frames(tmp_path / "notes.txt"))
    (tmp_path / "notes.bin").write_bytes(b"\xff" * 200)
    with pytest.raises(DumpFormatError, match="notes.bin"):
        list(dumps.iter_frames(tmp_path / "notes.bin"))


def test_frame_without_atoms_is_yielded_empty(tmp_path):
    empty = Frame(0, BOX, {c: np.empty(0) for c in dumps.DEFAULT_COLUMNS})
    write_text(tmp_path / "d.dump", [empty, make_frame(5)])
    got = list(dumps.iter_frames(tmp_path / "d.dump"))
    assert [f.natoms for f in got] == [0, 50]


def test_start_step_skips_earlier_frames(tmp_path):
    frames = [make_frame(s) for s in (0, 10, 20, 30)]
    write_text(tmp_path / "d.dump", frames)
    write_binary(tmp_path / "d.bin", frames)
    for name in ("d.dump", "d.bin"):
        assert [f.step for f in dumps.iter_frames(tmp_path / name, start_step=20)] == [20, 30]


def test_small_read_and_batch_sizes_give_the_same_frames(tmp_path, monkeypatch):
    frames = [make_frame(s, n=n) for s, n in zip(range(0, 60, 10), (5, 500, 1, 300, 300, 40))]
    write_text(tmp_path / "d.dump", frames)
    reference = list(dumps.iter_frames(tmp_path / "d.dump"))
    monkeypatch.setattr(dumps, "READ_BYTES", 1000)  # frames span many reads
    monkeypatch.setattr(dumps, "BATCH_BYTES", 3000)
    for f, e in zip(dumps.iter_frames(tmp_path / "d.dump"), reference, strict=True):
        for c in e.columns:
            np.testing.assert_array_equal(f.columns[c], e.columns[c])


def test_frames_whose_lines_suddenly_shorten_are_split_right(tmp_path):
    """The reader skips ahead by the last frame's length to find a frame's end; grains coming
    to rest (`0` instead of `-1.23456e-05`) make frames much shorter."""
    frames = []
    for step in range(8):
        frame = make_frame(step, n=300)
        if step in (2, 3, 4, 6):
            frame = Frame(step, BOX, {c: np.zeros_like(v) if c not in ("id", "type") else v
                                      for c, v in frame.columns.items()})
        frames.append(frame)
    write_text(tmp_path / "d.dump", frames)
    for start in (None, 3):
        got = list(dumps.iter_frames(tmp_path / "d.dump", start_step=start))
        expected = frames if start is None else frames[start:]
        assert [f.step for f in got] == [f.step for f in expected]
        for f, e in zip(got, expected):
            assert_sorted_equal(f, e)


def test_text_reader_memory_stays_bounded_by_a_few_batches(tmp_path, monkeypatch):
    monkeypatch.setattr(dumps, "READ_BYTES", 64 << 10)
    monkeypatch.setattr(dumps, "BATCH_BYTES", 64 << 10)
    path = tmp_path / "long.dump"
    frame = make_frame(0, n=400, shuffle=False)
    with open(path, "wb") as fh:
        for step in range(300):
            dumps.write_text_frame(fh, Frame(step, BOX, frame.columns))
    size = path.stat().st_size
    tracemalloc.start()
    n = sum(1 for _ in dumps.iter_frames(path))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n == 300
    assert size > 5e6 and peak < 1e6, (size, peak)  # Python and numpy memory (not Arrow's)


# -------------------------------------------------------------------------------------------
# synthetic binary

def test_binary_from_several_processes_reads_as_one_sorted_frame(tmp_path):
    frames = [make_frame(s, n=101) for s in (0, 7)]
    write_binary(tmp_path / "d.bin", frames, nchunk=3)
    got = list(dumps.iter_frames(tmp_path / "d.bin"))
    for f, e in zip(got, frames, strict=True):
        assert_sorted_equal(f, e, rtol=0)
        assert f.columns["id"].dtype == np.int64


def test_binary_columns_come_from_the_caller(tmp_path):
    cols = ("x", "id", "z", "type", "y")
    frames = [make_frame(s, columns=cols) for s in (0, 1)]
    write_binary(tmp_path / "d.bin", frames)
    got = list(dumps.iter_frames(tmp_path / "d.bin", columns=cols))
    for f, e in zip(got, frames):
        assert_sorted_equal(f, e, rtol=0)
    with pytest.raises(DumpFormatError, match="5 values per atom.*default columns are 9"):
        list(dumps.iter_frames(tmp_path / "d.bin"))


def test_binary_frames_gather_vectors_as_their_columns(tmp_path):
    frames = [make_frame(0, n=31, shuffle=False), make_frame(1, n=31)]  # in id order or not
    write_binary(tmp_path / "d.bin", frames)
    got = list(dumps.iter_frames(tmp_path / "d.bin"))
    assert got[0].table is not None and got[1].table is None  # sorted: no longer the file's
    for frame in got:
        for names in (("x", "y", "z"), ("vx", "vy", "vz"), ("x", "z"), ("radius",),
                      ("type", "x")):
            vectors = frame.vectors(*names)
            assert vectors.dtype == np.float64 and vectors.flags.c_contiguous
            np.testing.assert_array_equal(
                vectors, np.column_stack([frame.columns[n] for n in names]))
        with pytest.raises(KeyError):
            frame.vectors("fx", "fy", "fz")


def test_truncated_last_binary_frame_is_reported_and_skipped(tmp_path):
    frames = [make_frame(s) for s in (0, 1, 2)]
    write_binary(tmp_path / "d.bin", frames, nchunk=2)
    raw = (tmp_path / "d.bin").read_bytes()
    frame_bytes = len(raw) // 3
    for cut in (len(raw) - 1, len(raw) - frame_bytes + 50, len(raw) - frame_bytes + 101):
        (tmp_path / "cut.bin").write_bytes(raw[:cut])
        with pytest.warns(TruncatedFrameWarning, match="cut.bin"):
            got = list(dumps.iter_frames(tmp_path / "cut.bin"))
        assert [f.step for f in got] == [0, 1]


# -------------------------------------------------------------------------------------------
# real LIGGGHTS output

DECK = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
region box block 0 0.1 0 0.01 0 0.1 units box
create_box 1 box
neighbor 0.002 bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype 5.e6
fix m2 all property/global poissonsRatio peratomtype 0.45
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.3
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 1e-5
fix w1 all wall/gran model hertz tangential history primitive type 1 xplane 0
fix w2 all wall/gran model hertz tangential history primitive type 1 xplane 0.1
fix w3 all wall/gran model hertz tangential history primitive type 1 yplane 0
fix w4 all wall/gran model hertz tangential history primitive type 1 yplane 0.01
fix w5 all wall/gran model hertz tangential history primitive type 1 zplane 0
fix gravity all gravity 9.81 vector 0 0 -1
fix t1 all particletemplate/sphere 15485863 atom_type 1 density constant 2500 radius constant 0.0015
fix t2 all particletemplate/sphere 15485867 atom_type 1 density constant 2500 radius constant 0.002
fix dist all particledistribution/discrete 32452843 2 t1 0.5 t2 0.5
fix ins all insert/pack seed 32452867 distributiontemplate dist maxattempt 200 insert_every once &
    overlapcheck yes all_in yes vel constant 0 0 0 region box particles_in_region 300
fix integrate all nve/sphere
thermo 1000
run 1
unfix ins
reset_timestep 0
set group all type 1
variable s equal step
variable t equal step*dt
variable ke equal ke
variable x1 equal x[1]
variable z1 equal z[1]
fix series all print 100 "${s} ${t} ${x1} ${ke} ${z1}" file series.txt screen no &
    title "# step time_s x1_m ke_J z1_m"
dump text all custom 500 strobe.dump id type x y z vx vy vz radius
dump_modify text sort id
dump full all custom 500 full.dump id type x y z vx vy vz radius
dump_modify full sort id format "%d %d %.10e %.10e %.10e %.10e %.10e %.10e %.10e"
dump bin all custom 500 strobe.bin id type x y z vx vy vz radius
dump_modify bin sort id
dump each all custom 500 frame_*.dump vz radius x id z type y
run 3000
"""


@pytest.fixture(scope="session")
def liggghts_run(tmp_path_factory):
    """A real LIGGGHTS run: 300 spheres settling for 3000 steps, dumped every 500 steps as
    sorted text (default and full-precision formats), binary, and unsorted one file per frame."""
    exe = shutil.which("liggghts")
    if exe is None:
        pytest.skip("liggghts is not installed")
    folder = tmp_path_factory.mktemp("liggghts")
    (folder / "in.deck").write_text(DECK)
    done = subprocess.run(["stdbuf", "-oL", exe, "-in", "in.deck", "-log", "log.liggghts"],
                          cwd=folder, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stdout.decode(errors="replace")[-2000:]
    return folder


STEPS = list(range(0, 3001, 500))


@pytest.mark.liggghts
def test_real_text_and_binary_dumps_give_the_same_arrays(liggghts_run):
    text = list(dumps.iter_frames(liggghts_run / "strobe.dump"))
    full = list(dumps.iter_frames(liggghts_run / "full.dump"))
    binary = list(dumps.iter_frames(liggghts_run / "strobe.bin"))
    each = list(dumps.iter_frames(str(liggghts_run / "frame_*.dump")))
    for frames in (text, full, binary, each):
        assert [f.step for f in frames] == STEPS
        assert all(f.natoms == 300 for f in frames)
    for t, u, b, e in zip(text, full, binary, each):
        np.testing.assert_array_equal(b.box, t.box)
        assert b.boundary == t.boundary == ("ff", "ff", "ff")
        for name in dumps.DEFAULT_COLUMNS:
            np.testing.assert_allclose(t.columns[name], b.columns[name], rtol=1e-5, atol=0)
            np.testing.assert_allclose(u.columns[name], b.columns[name], rtol=1e-10, atol=0)
        for name in e.columns:
            np.testing.assert_array_equal(e.columns[name], t.columns[name])
        np.testing.assert_array_equal(b.columns["id"], np.arange(1, 301))
    assert len(np.unique(binary[-1].columns["radius"])) == 2


@pytest.mark.liggghts
def test_writers_reproduce_real_files_byte_for_byte(liggghts_run):
    """So that the synthetic benchmark and test files are in LIGGGHTS' exact format."""
    for name, fmt in (("strobe.dump", None), ("full.dump", PROJECT_FORMAT)):
        out = io.BytesIO()
        for f in dumps.iter_frames(liggghts_run / name):
            dumps.write_text_frame(out, f, fmt=fmt)
        assert out.getvalue() == (liggghts_run / name).read_bytes(), name
    out = io.BytesIO()
    for f in dumps.iter_frames(liggghts_run / "strobe.bin"):
        dumps.write_binary_frame(out, f)
    assert out.getvalue() == (liggghts_run / "strobe.bin").read_bytes()


@pytest.mark.liggghts
def test_real_binary_cut_while_running_keeps_the_complete_frames(liggghts_run, tmp_path):
    raw = (liggghts_run / "strobe.bin").read_bytes()
    (tmp_path / "cut.bin").write_bytes(raw[:len(raw) - 1000])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = [f.step for f in dumps.iter_frames(tmp_path / "cut.bin")]
    assert got == STEPS[:-1]
    assert any(issubclass(w.category, TruncatedFrameWarning) for w in caught)
