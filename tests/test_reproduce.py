"""The reproduction: its measurements on prescribed fields with known answers, the sorting of a
study's runs into ensembles, and a reduced reproduction run end to end (LIGGGHTS, Dask, HDF5,
analysis, report)."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.physics.convection import MeanField, stream_function
from analysis.reports.measurements import (cell_speed, flow_by_region, local_exponents, power_law,
                                   roll_fluxes, steady_window)
from analysis.reports.reproduction import FIGURES
from analysis.reports.records import MEASURE_VERSION
from liggghts_driver.flows.reproduce import roles, study_file
from liggghts_driver.study import load_study
from tests.synthetic_roll import A, H, L, roll_velocity

ROOT = Path(__file__).resolve().parents[1]
REDUCED = ROOT / "tests" / "reproduce" / "reduced.toml"


def field_from(u, w, x_edges, z_edges, stderr=0.0):
    shape = u.shape
    se = np.full(shape, stderr)
    return MeanField(x_edges, z_edges, u, w, se, se.copy(), np.full(shape, 50))


def roll_field(n=40):
    x_edges, z_edges = np.linspace(0, L, n + 1), np.linspace(0, H, n + 1)
    x, z = np.meshgrid(0.5 * (x_edges[1:] + x_edges[:-1]), 0.5 * (z_edges[1:] + z_edges[:-1]), indexing="ij")
    return field_from(*roll_velocity(x, z), x_edges, z_edges)


def test_the_steady_window_is_the_last_half_of_the_cycles_and_at_least_three():
    assert steady_window(12) == 6
    assert steady_window(300) == 150
    assert steady_window(4) == 1
    assert steady_window(2) == 0


def test_cell_speed_removes_the_noise_floor_and_keeps_a_real_flow():
    rng = np.random.default_rng(1)
    sigma, shape = 1e-4, (30, 20)
    edges = np.linspace(0, 0.1, 31), np.linspace(0, 0.06, 21)
    noise = field_from(rng.normal(0, sigma, shape), rng.normal(0, sigma, shape), *edges, stderr=sigma)
    raw = np.hypot(noise.u, noise.w).mean()
    assert raw > sigma  # the floor a plain |u| would report for no flow at all
    assert np.nanmean(cell_speed(noise)) < 0.45 * raw
    flow = field_from(10 * sigma + rng.normal(0, sigma, shape), rng.normal(0, sigma, shape), *edges, stderr=sigma)
    assert np.nanmean(cell_speed(flow)) == pytest.approx(10 * sigma, rel=0.02)


def test_the_prescribed_roll_goes_down_the_wall_and_back_along_the_surface():
    fld = roll_field()
    out = flow_by_region(fld, fld.x, np.full(len(fld.x), H), layer_m=0.1 * H)
    assert out["w_wall"] < 0 and out["u_surface"] < 0
    assert sum(out[f"share_{r}"] for r in ("wall", "surface", "bulk")) == pytest.approx(1.0)
    # the bulk holds most cells of this roll, and its speed vanishes nowhere but at the centre
    assert out["share_bulk"] > out["share_wall"]
    roll, counter = roll_fluxes(stream_function(fld))
    assert roll == pytest.approx(A, rel=0.03)
    assert counter < 0.03 * A
    reverse = field_from(-fld.u, -fld.w, fld.x_edges, fld.z_edges)
    assert roll_fluxes(stream_function(reverse))[1] == pytest.approx(A, rel=0.03)


def test_power_laws_recover_their_exponent_and_its_local_values():
    rng = np.random.default_rng(2)
    x = np.repeat([0.0025, 0.005, 0.0075, 0.01], 5)
    y = 3.0 * x**1.7 * rng.lognormal(0, 0.1, len(x))
    fit = power_law(x, y)
    assert abs(fit["exponent"] - 1.7) < 3 * fit["exponent_err"] and fit["exponent_err"] < 0.1
    levels = np.array([0.001, 0.002, 0.004])
    loc = local_exponents(levels, levels**2, 0.05 * levels**2)
    assert np.allclose(loc["exponent"], 2.0)
    assert np.allclose(loc["exponent_err"], np.hypot(0.05, 0.05) / np.log(2))
    assert np.isnan(power_law([1, 1, 1], [1, 2, 3])["exponent"])  # one stroke: no exponent


def test_the_reproduction_studies_load_and_sort_into_their_ensembles():
    small = roles(load_study(study_file("small")))
    assert len(small) == 24 and sorted(small.loc[small["sweep"], "amplitude_m"].unique()) == [0.0025, 0.005, 0.0075, 0.01]
    ref = small[small["at_ref"]]
    assert set(ref["initial_slope_deg"]) == {0.0, 11.5, 30.0}  # 10.4: beta_cyclic of the calibrated mixture
    assert (ref["lid_kg"] > 0).sum() == 3 and (~ref["base_material"]).sum() == 3
    paper = roles(load_study(study_file("paper")))
    assert paper["amplitude_m"].max() == 0.04 and paper["cycles"].min() >= 100
    assert load_study(study_file("paper")).runs[0].scene.geometry.length_m == 0.5


@pytest.mark.liggghts
def test_a_reduced_reproduction_runs_end_to_end_and_writes_its_report(tmp_path):
    report = tmp_path / "docs" / "reproduction.md"
    cmd = [sys.executable, "-m", "liggghts_driver.cli", "reproduce", "--study", str(REDUCED),
           "--runs", str(tmp_path / "runs"), "--report", str(report), "--workers", "2"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    text = report.read_text()
    for section in ("1. Active and passive", "2. The slope", "3. Hardening", "4. The flow", "5. Open questions", "Cost"):
        assert f"## {section}" in text
    assert re.search(r"\(10 runs measured through their result files under `[^`]*results/reproduce-reduced/?`, 0 missing\)", text)
    figures = re.findall(r"!\[[^\]]*\]\((figures/reproduction/[^)]+)\)", text)
    assert sorted(Path(f).name for f in figures) == sorted(FIGURES)
    for f in figures:
        assert (report.parent / f).stat().st_size > 10_000
    # every figure says which runs made it, with their model and cost
    captions = [line for line in text.splitlines() if line.startswith("*") and "Runs:" in line]
    assert len(captions) == len(FIGURES)
    assert all("Model: inplane, E = 2e+06 Pa" in c and "s of LIGGGHTS" in c for c in captions)
    # the calibrated angle and the Coulomb comparison are numbers, not placeholders
    section1 = text[text.index("## 1."):text.index("## 2.")]
    row = next(line for line in section1.splitlines() if line.startswith("| x0 = 6 mm | "))
    phi = float(row.split("|")[2].split("+/-")[0])
    assert 5 < phi < 45
    exponent = re.search(r"Convection speed: a power law through all runs gives x0\^(-?[\d.]+) \(SE ([\d.]+), "
                         r"(\d+) dof\)", text)
    assert exponent and np.isfinite(float(exponent.group(1))) and int(exponent.group(3)) >= 1
    # the lid against the free runs at the same stroke: each observable's effect with Welch's interval
    lid = text[text.index("### What does a lid change?"):text.index("## Cost")]
    speed_row = next(line for line in lid.splitlines() if line.startswith("| convection speed | mm/cycle |"))
    assert re.search(r"\| x [\d.]+ \([\d.]+ to [\d.]+\) \| [\d.e-]+ \| [\d.e-]+ \|$", speed_row), speed_row
    assert "- The lid: a lid of 5 g (2 runs against 2 free)" in text
    # ensemble numbers carry their n, and comparisons with theory a Student-t p-value
    assert "(n = 2)" in section1
    assert re.search(r"combined SD, p = [\d.e-]+ with n = \d", text)

    # every finished run left a result file of standard JSON with its measurements, scene and cost
    study = load_study(REDUCED)
    results = tmp_path / "runs" / "results" / study.name
    records = {p.stem: json.loads(p.read_text(), parse_constant=_no_constant) for p in results.glob("*.json")}
    assert sorted(records) == sorted(r.id for r in study.runs)
    for rec in records.values():
        assert rec["status"] == "done" and rec["scene"]["bulldozer"]["cycles"] == rec["cost"]["cycles"]
        assert rec["cost"]["core_s"] > 0 and rec["provenance"]["git_commit"] is not None
        assert len(rec["measured"]["per_cycle"]["beta_deg"]) == rec["measured"]["row"]["n_cycles"] + 1
        assert "path" not in rec["metrics"]
        assert rec["measured"]["version"] == MEASURE_VERSION
        # the boundary fluxes are measured (null where the roll does not turn the paper's way)
        row = rec["measured"]["row"]
        assert {f"flux_{b}{k}" for b in ("wall", "surface", "band") for k in ("", "_se", "_share")} <= set(row)
        share = row["bulk_flux_share"]
        assert share is None or 0.0 <= share <= 1.0
    # the report's headline numbers, machine-readable, each ensemble with its n and t interval
    summary = json.loads(report.with_suffix(".json").read_text(), parse_constant=_no_constant)
    numbers = {n["key"]: n for n in summary["numbers"]}
    phi_entry = numbers["base.phi_calibrated_deg"]
    assert phi_entry["n"] == 2 and phi_entry["mean"] == pytest.approx(phi, abs=0.05)
    assert phi_entry["ci95_half_width"] > 0
    assert numbers["sweep.speed_exponent"]["dof"] >= 1 and summary["runs_measured"] == 10
    # each question the runs bear on has its answer, before the summary, with its status
    answers = text[text.index("## The answers"):text.index("## Summary")]
    assert [a["question"][:2] for a in summary["answers"]] == ["1.", "2.", "3.", "4.", "5."]
    for a in summary["answers"]:
        assert f"| {a['question']} | " in answers and a["test"] and (a["settled"] or a["closes"])

    # without the run folders, a second call runs nothing and rewrites the same report, figures
    # included, from the result files alone
    shutil.rmtree(tmp_path / "runs" / study.name)
    for f in figures:
        (report.parent / f).unlink()
    again = subprocess.run(cmd[:-2] + ["--no-run"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert report.read_text() == text
    for f in figures:
        assert (report.parent / f).stat().st_size > 10_000


def _no_constant(name):
    raise ValueError(f"{name} is not standard JSON")


def test_a_report_with_no_finished_run_says_so(tmp_path):
    cmd = [sys.executable, "-m", "liggghts_driver.cli", "reproduce", "--study", str(REDUCED),
           "--runs", str(tmp_path / "runs"), "--report", str(tmp_path / "r.md"), "--no-run"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert "no finished run to report on (10 missing)" in done.stderr
    assert not (tmp_path / "r.md").exists()


def test_the_runs_table_gives_each_settings_median_band_inertial_number(tmp_path):

    from analysis.reports.context import Measured
    from analysis.reports.document import Doc

    runs = pd.DataFrame({"setting": ["a", "a", "a", "b"], "n_grains": [500] * 4, "n_cycles": [8] * 4,
                         "steady_from_cycle": [4] * 4, "wall_s": [60.0] * 4,
                         "particle_steps_per_s": [9e6] * 4, "model": ["inplane"] * 4,
                         "inertial_number_band_median": [1e-3, 2e-3, 4e-3, None],
                         "psi6_mean": [0.40, 0.44, 0.42, 0.5], "psi6_mean_max": [0.41, 0.47, 0.43, 0.52],
                         "length_m": [0.2] * 4, "wedge_needs_m": [0.115] * 3 + [float("nan")]})
    doc = Doc(Measured(runs, {}, {}, "s", "s.toml", "runs", []), tmp_path / "figures", tmp_path)
    doc.runs_table()
    header, _, row_a, row_b = doc.lines[2:6]
    assert header.endswith("| inertial number in the band (median) | psi6, last frame: median (largest over the run) "
                           "| box / cyclic wedge needs (m) |")
    assert row_a.endswith("| 0.002 | 0.42 (0.47) | 0.2 / 0.115 |") and row_b.endswith("| n/a | 0.50 (0.52) | n/a |")


def test_the_campaign_study_holds_its_wedges_and_spans_one_to_four_diameters():
    from liggghts_driver.flows.box import wedge_warning

    study = load_study(study_file("campaign"))
    scenes = [r.scene for r in study.runs]
    assert len(scenes) == 94 and all(s.bulldozer.until_steady for s in scenes)
    assert all(s.bulldozer.steady_window_cycles >= 20 for s in scenes)  # 6 stopped rising slopes
    assert [wedge_warning(s) for s in scenes] == [None] * 94
    # more seeds where 4 left an answer open: 9 for each start at 20 mm, and for question 2's local
    # exponents 7 at 5 and 10 mm, 16 at 15 and 20 mm (the flat start)
    per_setting = pd.Series([(s.bulldozer.amplitude_m, s.geometry.initial_slope_deg) for s in scenes
                             if s.material.rolling_friction == scenes[0].material.rolling_friction and s.lid is None
                             and not s.bulldozer.rough_face]).value_counts()
    assert per_setting[(0.02, 9.2)] == per_setting[(0.02, 25.0)] == 9
    assert per_setting[(0.005, 0.0)] == per_setting[(0.01, 0.0)] == 7
    assert per_setting[(0.015, 0.0)] == per_setting[(0.02, 0.0)] == 16
    # the 5 mm stroke, still creeping when its slope first read steady, is read over cycles 40-81, the
    # 10 mm one past its transient over 20-41; the larger strokes from their first steady check on
    assert {s.bulldozer.min_cycles for s in scenes if s.bulldozer.amplitude_m == 0.005} == {81}
    assert {s.bulldozer.min_cycles for s in scenes if s.bulldozer.amplitude_m == 0.01} == {41}
    assert {s.bulldozer.min_cycles for s in scenes if s.bulldozer.amplitude_m == 0.015} == {None}
    # the rough face near the edge of the domain of the cyclic solution: rolling 0.6 (stated from the
    # demo pile's calibration, 2 phi + phi_w = 94; this pile's own says 85) and 0.9 (stated 90.6)
    rough = [s for s in scenes if s.bulldozer.rough_face]
    assert sorted({s.material.rolling_friction for s in rough}) == [0.6, 0.9] and len(rough) == 8
    # no steady slope to wait for at the edge: one check, at the end of 21 cycles
    assert {(s.bulldozer.cycles, s.bulldozer.steady_window_cycles) for s in rough} == {(21, 20)}
    for s in rough:
        m = s.material
        assert 2 * m.bulk_friction_deg + m.bulk_wall_friction_deg >= 90
    # each calibrated apart from the campaign's seeds, in a seeds file that names its scene
    from liggghts_driver.flows.reproduce import material_of
    calibrated = {material_of(json.loads(f.read_text())["scene"])
                  for f in (ROOT / "runs" / "results" / "campaign-calibration").glob("seeds-*.json")
                  if "scene" in json.loads(f.read_text())}
    assert {material_of(s.to_dict()) for s in rough} <= calibrated
    # the lid at the paper's ratio, 0.6-2.6% of the pile's weight; phi from the 12-seed calibration
    lids = [s for s in scenes if s.lid is not None]
    assert len(lids) == 4 and all(s.bulldozer.amplitude_m == 0.02 for s in lids)
    from liggghts_driver.derived import derive
    assert all(0.006 < s.lid.mass_kg / (derive(s).n_grains_estimate * derive(s).grain_mass_kg) < 0.026 for s in lids)
    assert study.calibration == "campaign-calibration"
    d = scenes[0].grains.diameter_m
    assert min(s.geometry.height_m for s in scenes) >= 20 * d
    assert sorted({s.bulldozer.amplitude_m / d for s in scenes}) == pytest.approx([1, 2, 3, 4])
    base_scenes = [s for s in scenes if s.material.friction_deg == scenes[0].material.friction_deg]
    starts = {(s.geometry.initial_slope_deg, s.geometry.initial_slope_pivot) for s in base_scenes}
    # flat, at the calibrated pile's beta_cyclic (equal mass), and steeper
    pooled = json.loads((ROOT / "runs" / "results" / "campaign-calibration" / "pooled.json").read_text())
    at_beta = {a for a, pivot in starts if pivot == "middle" and a < 20}
    assert len(at_beta) == 1 and at_beta.pop() == pytest.approx(pooled["beta_cyclic_deg"], abs=0.06)
    assert starts >= {(0.0, "wall"), (25.0, "middle")} and len(starts) == 3
    base_phi = {s.material.bulk_friction_deg for s in base_scenes}
    assert len(base_phi) == 1 and base_phi.pop() == pytest.approx(pooled["phi_from_ratio_deg"], abs=0.06)
    # the second friction regime's starts: flat, at its beta_cyclic (20.5 deg at phi 23.9, phi_w 10) and
    # steeper (7, 7 and 4 seeds), with the flat pile's grains, sloped over a stretch that holds the slope's window
    from analysis.physics.coulomb import predict
    strong = [s for s in scenes if s.material.rolling_friction == 0.3]
    by_start = pd.Series([s.geometry.initial_slope_deg for s in strong]).value_counts().to_dict()
    assert by_start == {0.0: 7, 20.5: 7, 30.0: 4}
    # the flat start, 2.4 deg below the sloped ones over cycles 10-21 and still climbing over 22-41, is
    # read over 42-61: one check, at its bound
    assert {(s.bulldozer.min_cycles, s.bulldozer.cycles) for s in strong if s.geometry.initial_slope_deg == 0} == {(61, 61)}
    assert {s.bulldozer.min_cycles for s in strong if s.geometry.initial_slope_deg} == {None}
    assert predict(23.9, 10.0)["beta_cyclic_deg"] == pytest.approx(20.5, abs=0.1)   # phi rounded
    # calibrated apart from its runs since (runs/campaign-calibration-strong.toml, seeds 11-40)
    assert {material_of(s.to_dict()) for s in strong} <= calibrated
    flat_grains = derive(next(s for s in strong if s.geometry.initial_slope_deg == 0)).n_grains_estimate
    for s in (s for s in strong if s.geometry.initial_slope_deg):
        g = s.geometry
        assert g.initial_slope_pivot == "middle" and abs(derive(s).n_grains_estimate - flat_grains) <= 1
        assert g.initial_slope_length_m >= 2 * d + g.height_m + s.bulldozer.amplitude_m


def test_the_slope_drift_is_the_trend_of_the_window_only():

    from analysis.reports.localisation import slope_drift

    rng = np.random.default_rng(3)
    cycles = np.arange(21)
    rising = np.where(cycles < 10, 2.0 * cycles, 20 + 0.5 * (cycles - 10)) + rng.normal(0, 0.2, 21)
    steady = np.minimum(cycles, 8) + rng.normal(0, 0.2, 21)  # rises, then flat over its window
    per_cycle = {"a": pd.DataFrame({"beta_deg": rising}, index=cycles),
                 "b": pd.DataFrame({"beta_deg": steady}, index=cycles),
                 "c": pd.DataFrame({"beta_deg": [1.0, np.nan, 2.0]}, index=[0, 1, 2])}
    runs = pd.DataFrame({"run_id": ["a", "b", "c"], "steady_from_cycle": [10, 10, 1]}, index=[5, 6, 7])
    d = slope_drift(per_cycle, runs)
    assert list(d.index) == [5, 6, 7]
    assert d[5] == pytest.approx(0.5, abs=0.05) and abs(d[6]) < 0.05 and np.isnan(d[7])


def test_the_lid_comparison_recovers_a_prescribed_ratio_and_difference():

    from analysis.reports.lid import lid_comparison

    rng = np.random.default_rng(7)
    n = 40
    free = pd.DataFrame({"speed": 1e-3 * np.exp(rng.normal(0, 0.2, n)),
                         "beta_steady_deg": rng.normal(9.0, 0.5, n)})
    lid = pd.DataFrame({"speed": 0.5e-3 * np.exp(rng.normal(0, 0.2, n)),
                        "beta_steady_deg": rng.normal(7.0, 0.5, n)})
    t = lid_comparison(free, lid).set_index("column")
    assert list(t.index) == ["speed", "beta_steady_deg"]   # observables absent from both are left out
    speed, beta = t.loc["speed"], t.loc["beta_steady_deg"]
    assert speed["as_ratio"] and speed["low"] < 0.5 < speed["high"] and speed["effect"] == pytest.approx(0.5, rel=0.15)
    assert speed["p"] < 1e-6 and speed["unit"] == "mm/cycle" and speed["lid"].mean() == pytest.approx(0.5, rel=0.15)
    assert not beta["as_ratio"] and beta["low"] < -2.0 < beta["high"] and beta["p"] < 1e-6
    assert speed["p"] <= speed["p_holm"] <= 2 * speed["p"] and beta["p"] <= beta["p_holm"] <= 2 * beta["p"]
    # one run on a side, or a magnitude that is not positive: no effect, no test
    one = lid_comparison(free.iloc[:1], lid).set_index("column")
    assert np.isnan(one.loc["speed", "effect"]) and np.isnan(one.loc["beta_steady_deg", "p"])
    bad = lid_comparison(free.assign(speed=-free["speed"]), lid).set_index("column")
    assert np.isnan(bad.loc["speed", "p"]) and np.isfinite(bad.loc["beta_steady_deg", "p"])


def test_the_lid_question_is_settled_by_the_flow_or_the_slope_not_by_another_observable(tmp_path):
    from analysis.reports.context import Measured
    from analysis.reports.document import Doc
    from analysis.reports.lid import _lid_answer, lid_comparison

    rng = np.random.default_rng(3)
    n = 16

    def ensemble(speed, slope, alpha):
        return pd.DataFrame({"speed": speed * np.exp(rng.normal(0, 0.2, n)), "beta_steady_deg": rng.normal(slope, 0.5, n),
                             "alpha_push_deg": rng.normal(alpha, 0.5, n)})

    def answer(lid):
        doc = Doc(Measured(pd.DataFrame({"x": [1]}), {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
        _lid_answer(doc, 0.003, lid_comparison(free, lid), 1000.0)
        return doc.answers[0]

    free = ensemble(1e-3, 9.0, 32.0)
    # the push's failure angle 3 deg lower (resolved), the speed and the slope as without the lid
    same = ensemble(1e-3, 9.0, 29.0)
    a = answer(same)
    assert a.answer.startswith("changes failure angle of the push, not the flow's speed or the slope by a resolved "
                               "amount (convection speed x ")
    assert not a.settled and a.closes.startswith("the speed's ratio: to resolve ")
    # the intervals straddle no change: what they exclude in the paper's direction is their lower end
    table = lid_comparison(free, same).set_index("column")
    assert table.loc["speed", "low"] < 1 < table.loc["speed", "high"]
    assert (f"; in the paper's direction these intervals exclude a slowing of more than "
            f"{(1 - table.loc['speed', 'low']) * 100:.0f}%") in a.answer
    if table.loc["beta_steady_deg", "low"] < 0 < table.loc["beta_steady_deg", "high"]:
        assert f" and a flattening of more than {-table.loc['beta_steady_deg', 'low']:.2g} deg" in a.answer
    # the speed halved: settled, whatever else changes
    a = answer(ensemble(0.5e-3, 9.0, 29.0))
    assert a.settled and a.answer.startswith("changes convection speed, failure angle of the push (") and a.closes == ""
    assert "a slowing of more than" not in a.answer   # the interval lies below 1: a resolved slowing


def test_a_study_names_its_calibration_and_the_report_reads_phi_from_its_seeds(tmp_path):
    from liggghts_driver.flows.reproduce import calibration_phi
    from liggghts_driver.study import StudyError

    text = REDUCED.read_text().replace('base = "reduced-base.toml"', f'base = "{REDUCED.parent / "reduced-base.toml"}"')
    (tmp_path / "own.toml").write_text(text.replace('name = "reproduce-reduced"',
                                                    'name = "reproduce-reduced"\ncalibration = "pile-calibration"'))
    study = load_study(tmp_path / "own.toml")
    assert study.calibration == "pile-calibration" and load_study(REDUCED).calibration is None
    assert calibration_phi(load_study(REDUCED), tmp_path) == ({}, {}, {}, "", {})
    with pytest.raises(FileNotFoundError, match="pile-calibration.*holds no seeds-"):
        calibration_phi(study, tmp_path)
    folder = tmp_path / "results" / "pile-calibration"
    folder.mkdir(parents=True)
    for name, phis in (("seeds-1-2.json", [14.0, 16.0]), ("seeds-3-3.json", [15.0, None])):
        (folder / name).write_text(json.dumps({"runs": [{"phi_from_ratio_deg": v} for v in phis]}))
    # a file that names its scene calibrates that scene's material; one without, the base pile
    rough = {"material": {"friction_deg": 42.0, "wall_friction_deg": 42.0, "rolling_friction": 0.6},
             "bulldozer": {"rough_face": True}}
    forces = [(8.0, 0.25), (10.0, 0.22)]
    (folder / "seeds-rough-1-2.json").write_text(json.dumps({"scene": rough, "runs": [
        {"phi_from_ratio_deg": 25.0, "P_passive_rel": 8.0, "P_active_rel": 0.25, "core_s": 100.0, "cycle_core_s": 60.0},
        {"phi_from_ratio_deg": 27.0, "P_passive_rel": 10.0, "P_active_rel": 0.22, "core_s": 140.0, "cycle_core_s": 70.0}]}))
    # the same friction as cylinders, half of them turned: another material, never pooled with the discs'
    shape = {**rough, "bulldozer": {"rough_face": True, "amplitude_m": 0.02}, "model": {"kind": "cylinders"},
             "grains": {"length_m": 0.005, "turned_fraction": 0.5}}
    (folder / "seeds-shape-1-1.json").write_text(json.dumps({"scene": shape, "runs": [{"phi_from_ratio_deg": 31.0}]}))
    phi, pairs, seed_core_s, source, settings = calibration_phi(study, tmp_path)
    discs, cylinders = (42.0, 42.0, 0.6, True, "inplane", None, 0.0), (42.0, 42.0, 0.6, True, "cylinders", 0.005, 0.5)
    assert phi == {None: (14.0, 16.0, 15.0), discs: (25.0, 27.0), cylinders: (31.0,)}
    assert pairs == {None: (), discs: tuple(forces), cylinders: ()}   # the base's files carry no forces
    assert seed_core_s == {None: (), discs: (100.0, 140.0), cylinders: ()}   # only the seeds that record theirs
    assert source.endswith("results/pile-calibration")
    assert settings == {  # how the report names a calibrated material that has no runs of its own
        discs: {"setting": "contact friction 42 deg, rolling 0.6, wall friction 42 deg, rough face", "phi_w": 42.0,
                "seed_cycle_core_s": 65.0},   # the median of its seeds' cycles
        cylinders: {"setting": "x0 = 20 mm, cylinders of L = 5 mm, 50% turned, contact friction 42 deg, rolling 0.6, "
                               "wall friction 42 deg, rough face", "phi_w": 42.0, "seed_cycle_core_s": pytest.approx(np.nan, nan_ok=True)}}

    from analysis.reports.context import calibrate
    ref = pd.DataFrame({"initial_slope_deg": 0.0, "lid_kg": 0.0, "material": [(26.6, 10.0, 0.0, False, "inplane", None, 0.0)] * 2
                        + [discs] * 2 + [(42.0, 10.0, 0.3, False, "inplane", None, 0.0)] * 2,
                        "base_material": [True, True, False, False, False, False], "setting": list("aabbcc"),
                        "wall_friction_deg": [10.0, 10.0, 42.0, 42.0, 10.0, 10.0],
                        "calib_phi_from_ratio_deg": [13.0, 13.5, 22.0, 23.0, 30.0, 31.0]})
    ref["calib_P_passive_rel"], ref["calib_P_active_rel"] = [2.0, 2.1, 7.0, 7.5, 3.0, 3.3], [0.5, 0.55, 0.3, 0.3, 0.4, 0.35]
    mats = calibrate(ref, phi, source, pairs, seed_core_s)
    assert [list(m["phi_values"]) for m in mats.values()] == [[14.0, 16.0, 15.0], [25.0, 27.0], [30.0, 31.0]]
    assert [m["source"] for m in mats.values()][1:] == [source, "the first cycle of these runs"]
    # the joint fit from the same seeds as phi: the calibration's forces, else the runs' first cycles
    from analysis.physics.calibration import fit_angles
    base, rough_mat, strong = mats.values()
    assert base["joint"] is None   # its seeds carry no forces
    # a seed's cost is the median of those that record one, and unknown where none does
    assert rough_mat["seed_core_s"] == 120.0 and np.isnan(base["seed_core_s"]) and np.isnan(strong["seed_core_s"])
    assert rough_mat["joint"]["phi_deg"] == pytest.approx(fit_angles([8.0, 10.0], [0.25, 0.22])["phi_deg"])
    assert strong["joint"]["phi_deg"] == pytest.approx(fit_angles([3.0, 3.3], [0.4, 0.35])["phi_deg"])
    # a calibrated material without runs is a probe: placed on its side of the domain's edge alone
    from analysis.reports.context import probes
    found = probes(phi, settings, seed_core_s, set(mats), source, pairs)
    assert list(found) == [cylinders]   # the discs have runs, the base is never one
    assert found[cylinders]["phi"] == 31.0 and found[cylinders]["phi_w"] == 42.0 and found[cylinders]["source"] == source
    assert found[cylinders]["setting"] == settings[cylinders]["setting"] and np.isnan(found[cylinders]["seed_core_s"])
    assert found[cylinders]["joint"] is None   # one seed, no forces
    (tmp_path / "bad.toml").write_text(text.replace('name = "reproduce-reduced"', 'name = "x"\ncalibration = "../up"'))
    with pytest.raises(StudyError, match=re.escape("calibration = '../up': must name a folder of <root>/results/")):
        load_study(tmp_path / "bad.toml")


def test_a_study_names_its_shaken_pile_and_the_report_compares_each_start_with_it(tmp_path):

    from analysis.reports.context import Context, Measured
    from analysis.reports.document import Doc
    from analysis.reports.slope import _vibrated_repose
    from liggghts_driver.flows.reproduce import repose_runs

    text = REDUCED.read_text().replace('base = "reduced-base.toml"', f'base = "{REDUCED.parent / "reduced-base.toml"}"')
    (tmp_path / "own.toml").write_text(text.replace('name = "reproduce-reduced"',
                                                    'name = "reproduce-reduced"\nrepose = "pile-shaken"'))
    study = load_study(tmp_path / "own.toml")
    assert study.repose == "pile-shaken" and repose_runs(load_study(REDUCED), tmp_path) == (None, "")
    with pytest.raises(FileNotFoundError, match="pile-shaken.*no measured run with bulldozer.drive = box"):
        repose_runs(study, tmp_path)
    folder = tmp_path / "results" / "pile-shaken"
    folder.mkdir(parents=True)

    def record(drive, seed, settled, beta):
        return {"scene": {"bulldozer": {"drive": drive, "amplitude_m": 0.02, "period_s": 1.0}, "model": {"seed": seed}},
                "measured": {"row": {"beta_initial_deg": settled, "beta_steady_deg": beta, "speed": 1e-6},
                             "per_cycle": {"cycle": [0], "beta_deg": [beta]}}}
    # a wall-driven run and an unmeasured one in the folder are not the vibrated repose angle
    for name, rec in (("a", record("box", 1, 21.0, 11.0)), ("b", record("box", 2, 19.0, 12.0)),
                      ("c", record("wall", 3, 25.0, 30.0)), ("d", {"scene": {"bulldozer": {"drive": "box"}}})):
        (folder / f"{name}.json").write_text(json.dumps(rec))
    shaken, source = repose_runs(study, tmp_path)
    assert shaken["beta_steady_deg"].tolist() == [11.0, 12.0] and shaken["seed"].tolist() == [1, 2]
    assert shaken["speed"].tolist() == [1e-6, 1e-6] and source.endswith("results/pile-shaken")
    assert shaken["amplitude_m"].tolist() == [0.02, 0.02] and shaken["period_s"].tolist() == [1.0, 1.0]

    # a start far below the shaken pile differs (Welch's t over both ensembles), one at it does not;
    # the 20 deg start's seeds 1 and 2 settled as the shaken runs did (the same piles): a paired t
    starts = pd.DataFrame({"initial_slope_deg": [0.0] * 3 + [20.0] * 3, "seed": [1, 2, 3] * 2,
                           "beta_initial_deg": [0.1, 0.2, 0.3, 21.0, 19.0, 20.0],
                           "beta_steady_deg": [6.0, 6.2, 6.4, 11.0, 12.5, 11.2], "speed": [6e-4, 8e-4] * 3,
                           "amplitude_m": 0.02, "period_s": 1.0})
    # a run shaken harder in the same folder is not the wall's own motion: left out of the comparison
    harder = pd.DataFrame({"seed": [1], "amplitude_m": [0.04], "period_s": [0.5], "beta_initial_deg": [21.0],
                           "beta_steady_deg": [2.0], "speed": [1e-4]})
    shaken = pd.concat([shaken, harder], ignore_index=True)
    m = Measured(starts, {}, {}, "s", "s.toml", "runs/s", [])
    ctx = Context(starts, starts, starts, starts, {}, {}, {}, shaken, source)
    doc = Doc(m, tmp_path, tmp_path)
    tests = []
    sentence = _vibrated_repose(doc, ctx, starts, tests)
    paragraph = next(line for line in doc.lines if line.startswith("The third alternative"))
    assert "its grains moving 0.001 +/- 0 (n = 2) mm/cycle over the steady window, against 0.7 +/- 0.11 (n = 6)" \
        in paragraph, paragraph
    assert "vibrated repose angle 11.5 +/- 6.4 (n = 2) deg" in sentence
    assert re.search(r"flat start -5\.3 deg \(Welch t = -[\d.]+, p = [\d.e-]+, 3 and 2 runs: differs\)", sentence)
    assert "flat start" in sentence and "settled piles" not in sentence.split("20 deg start")[0]
    # pairs (11.0 - 11.0, 12.5 - 12.0): 0.25 +/- 3.2 deg, t = 1.00
    assert re.search(r"20 deg start \+0\.1 deg \(Welch t = [\d.]+, p = [\d.]+, 3 and 2 runs: not distinguishable; "
                     r"the same 2 settled piles, paired: 0\.25 \+/- 3\.2 \(n = 2\) deg, t = 1\.00, p = 0\.5: "
                     r"not distinguishable\)", sentence), sentence
    # the harder run against Coulomb's sliding block: its pile (seed 1) holds phi_s = 11.0 + atan(0.040)
    # = 13.3 deg, and at Gamma = 0.322 (atan 17.8 deg) the line is below 0: the surface flows flat
    table = [line for line in doc.lines if line.startswith("| ")]
    assert table[-1].startswith("| 40 | 0.5 | 0.322 | 1 | 21 (n = 1) | 2 (n = 1) | 0.1 (n = 1) | 0 (n = 1) | 2 (n = 1) |")
    assert table[-2].startswith("| 20 | 1 | 0.040 | 2 | ")
    keys = {n["key"]: n for n in doc.numbers}
    assert keys["shaken.beta_steady_deg[Gamma=0.322]"]["predicted_deg"] == [0.0]
    assert keys["base.vibrated_repose_deg"]["n"] == 2
    assert keys["base.beta_steady_minus_vibrated_repose_deg.start_0"]["p_value"] < 0.05
    assert keys["base.beta_steady_minus_vibrated_repose_deg.start_20"]["paired_difference_deg"] == [0.0, 0.5]
    # each start's test for the answers: Welch's p for the flat start, the paired p for the 20 deg one
    assert [t["start"] for t in tests] == [0.0, 20.0] and tests[0]["p"] < 0.05
    assert tests[1]["paired"] and tests[1]["p"] == pytest.approx(0.5, abs=0.01)
    assert _vibrated_repose(Doc(m, tmp_path, tmp_path), Context(starts, starts, starts, starts, {}, {}, {}),
                            starts, []) == ""


def test_the_shaken_piles_slope_is_set_against_coulombs_sliding_block_at_each_acceleration(tmp_path):

    from analysis.reports.context import Context, Measured
    from analysis.reports.document import Doc
    from analysis.reports.slope import _shaken_by_acceleration, gamma

    assert gamma(0.02, 1.0) == pytest.approx(0.5 * 0.02 * (2 * np.pi) ** 2 / 9.80665)
    own_gamma, hard_gamma = gamma(0.02, 1.0), gamma(0.0186, 0.5)
    # two piles holding phi_s = 20 and 22 deg: at the wall's motion they sit atan(Gamma) below it,
    # shaken at 0.15 g they should fall to phi_s - atan(0.15) = 11.5 and 13.5 deg
    at_wall = [phi - np.degrees(np.arctan(own_gamma)) for phi in (20.0, 22.0)]
    shaken = pd.DataFrame({"seed": [1, 2, 1, 2], "amplitude_m": [0.02, 0.02, 0.0186, 0.0186],
                           "period_s": [1.0, 1.0, 0.5, 0.5], "beta_initial_deg": [24.0] * 4,
                           "beta_steady_deg": at_wall + [12.5, 14.5], "speed": [1e-7] * 4})
    starts = pd.DataFrame({"seed": [1, 2], "amplitude_m": 0.02, "period_s": 1.0, "beta_steady_deg": [6.0, 6.0]})
    ctx = Context(starts, starts, starts, starts, {}, {}, {}, shaken, "results/shaken")
    doc = Doc(Measured(starts, {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    _shaken_by_acceleration(doc, ctx, starts)
    hard = {n["key"]: n for n in doc.numbers}[f"shaken.beta_steady_deg[Gamma={hard_gamma:.3f}]"]
    expected = [phi - np.degrees(np.arctan(hard_gamma)) for phi in (20.0, 22.0)]
    assert hard["predicted_deg"] == pytest.approx(expected) and expected[0] == pytest.approx(11.48, abs=0.01)
    row = next(line for line in doc.lines if line.startswith("| 18.6 | 0.5 | 0.150 | 2 | "))
    assert row.endswith("| 1.02 +/- 0 (n = 2) |")    # each pile 12.5 - 11.48 and 14.5 - 13.48 deg above its line
    # the line meets the bulldozed 6 deg at tan(21 - 6) = 0.27 g, 6.7 times the wall's 0.040
    assert "at Gamma = tan(phi_s - beta) = 0.27, 6.7 times the wall's own 0.040." in doc.lines[-2]
    # one acceleration only: no table
    single = Doc(Measured(starts, {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    _shaken_by_acceleration(single, Context(starts, starts, starts, starts, {}, {}, {}, shaken.iloc[:2], ""), starts)
    assert single.lines == []


def test_a_study_file_names_its_report_and_the_campaign_writes_docs_reproduction_md():
    from liggghts_driver.flows.reproduce import SCALES, report_path

    assert report_path(load_study(study_file("campaign"))) == Path("docs/reproduction.md")
    assert report_path(load_study(study_file("small"))) == Path("docs/reproduction-small.md")
    assert report_path(load_study(REDUCED)) == Path("docs/reproduce-reduced.md")   # no `report`: its name
    assert "campaign" in SCALES
    # every report a study names is a different file: no study overwrites another's
    names = [load_study(p).report for p in sorted(study_file("small").parent.glob("*.toml"))
             if not p.stem.endswith("-base")]
    named = [n for n in names if n]
    assert len(named) == len(set(named)) >= 6


def test_the_trend_toward_the_domains_edge_recovers_a_prescribed_line_and_needs_three_settings():
    from analysis.reports.localisation import toward_the_edge

    materials = {"a": {"phi": 15.0, "phi_w": 10.0}, "b": {"phi": 25.0, "phi_w": 10.0}, "c": {"phi": 25.0, "phi_w": 40.0}}
    rng = np.random.default_rng(3)
    rows = []
    for m, edge in (("a", 40.0), ("b", 60.0), ("c", 90.0)):
        for _ in range(4):
            rows.append({"material": m, "lid_kg": 0.0, "drive": "wall",
                         "bulk_flux_share": 0.5 + 0.004 * edge + rng.normal(0, 0.01),  # +0.04 per 10 deg
                         "share_bulk": 0.6 + rng.normal(0, 0.01), "beta_drift": np.nan})
    rows.append({"material": "a", "lid_kg": 0.003, "drive": "wall", "bulk_flux_share": 5.0, "share_bulk": 5.0,
                 "beta_drift": 0.0})   # a lid run is not part of the trend
    runs = pd.DataFrame(rows)
    t = toward_the_edge(runs, materials).set_index("observable")
    assert list(t.index) == ["bulk_flux_share", "share_bulk"]   # the drift is not measured
    flux = t.loc["bulk_flux_share"]
    assert flux["n"] == 12 and flux["settings"] == 3 and flux["span_deg"] == (40.0, 90.0) and flux["at_ceiling"] == 0
    assert abs(flux["per_10_deg"] - 0.04) < 3 * flux["se"] and flux["p"] < 1e-6
    assert t.loc["share_bulk", "p"] > 0.01   # no trend prescribed
    assert toward_the_edge(runs[runs["material"] != "c"], materials).empty   # two settings: no line
    capped = runs.assign(bulk_flux_share=runs["bulk_flux_share"].clip(upper=0.8))   # the 90 deg runs reach 0.86
    capped.loc[capped["bulk_flux_share"] >= 0.8, "bulk_flux_share"] = 1.0
    # its figure: a panel per share, the fitted line drawn from the fit itself, the edge at 90 deg
    from analysis.views.reproduction import edge_figure
    free = runs[runs["lid_kg"] == 0].assign(setting=lambda r: r["material"],
                                            edge_deg=lambda r: r["material"].map({"a": 40.0, "b": 60.0, "c": 90.0}))
    fig = edge_figure(free, toward_the_edge(runs, materials), {"a": 2.0, "b": 3.0, "c": 1.5})
    axes = fig.get_axes()
    assert [a.get_ylabel() for a in axes] == ["bulk share of the circulation", "bulk share of the speed"]
    line = next(ln for ln in axes[0].get_lines() if ln.get_color() == "k")
    assert list(line.get_xdata()) == [40.0, 90.0]
    assert line.get_ydata()[1] - line.get_ydata()[0] == pytest.approx(5 * flux["per_10_deg"])
    assert any(list(ln.get_xdata()) == [90.0, 90.0] for ln in axes[0].get_lines())   # axvline
    capped_flux = toward_the_edge(capped, materials).set_index("observable").loc["bulk_flux_share"]
    assert capped_flux["at_ceiling"] == 4
    # the rank test sees the same rise through the ceiling's ties: every 90 deg run above every other
    ok = capped["lid_kg"] == 0
    x = capped.loc[ok, "material"].map(lambda m: 2 * materials[m]["phi"] + materials[m]["phi_w"])
    expected = stats.kendalltau(x, capped.loc[ok, "bulk_flux_share"])
    assert capped_flux["tau"] == pytest.approx(expected.statistic) and capped_flux["tau_p"] == pytest.approx(expected.pvalue)
    assert capped_flux["tau"] > 0.5 and capped_flux["tau_p"] < 1e-3 and abs(t.loc["share_bulk", "tau"]) < 0.5


def test_question_4_names_a_probe_outside_the_domain_and_prices_its_runs(tmp_path):
    from analysis.reports.context import Measured
    from analysis.reports.document import Doc
    from analysis.reports.localisation import _localisation_answer, _probe

    base_flux, high_flux = pd.Series([0.80, 0.82, 0.84, 0.81]), pd.Series([0.99, 1.0, 0.98, 1.0])
    high = {"setting": "rough", "phi": 21.0, "phi_w": 42.0, "phi_values": np.array([20.0, 21.0, 22.0])}
    compared = [{"high": high, "edge": (84.0, 0.01, "inside the domain", 3.0),
                 "flux": (base_flux, high_flux, stats.ttest_ind(high_flux, base_flux, equal_var=False))}]
    probe = {"is_base": False, "setting": "cylinders", "phi": 27.0, "phi_w": 42.0, "source": "calib",
             "phi_values": np.array([26.0, 27.0, 28.0, 27.0]), "seed_core_s": 1800.0,
             "joint": {"phi_deg": 22.0, "phi_sd_deg": 1.5, "phi_w_deg": 15.0, "phi_w_sd_deg": 4.0, "n": 4, "at_bound": False}}
    doc = Doc(Measured(pd.DataFrame(), {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    probed = [_probe(doc, probe)]
    assert probed[0]["edge"][2] == "outside the domain"   # 96 deg, SE 0.82 from 4 seeds
    text = [line for line in doc.lines if line.startswith("Calibrated, not yet run: cylinders")][0]
    # the joint fit says what wall friction the wall mobilises, against the contact value the edge takes
    assert "phi_w = 15.0 +/- 4.0 deg (standard uncertainties, n = 4), so 2 phi + phi_w = 59.0 deg" in text
    bound = Doc(Measured(pd.DataFrame(), {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    _probe(bound, {**probe, "joint": {**probe["joint"], "phi_w_deg": 22.0, "at_bound": True}})
    assert "the angles run to the fit's bound (phi = 22.0, phi_w = 22.0 deg, n = 4)" in bound.lines[0]
    assert [n for n in doc.numbers if n["key"] == "domain_edge.material[cylinders]"][0]["value"] == 96.0
    _localisation_answer(doc, pd.DataFrame({"setting": [], "core_s": []}), compared, None, probed, (4, 21))
    answer = doc.answers[-1]
    assert not answer.settled   # a probe has no bulk share to compare
    assert "cylinders (calibrated, no runs yet): 2 phi + phi_w = 96.0" in answer.answer
    assert "none measured yet" not in answer.closes
    # 4 runs of 21 cycles, each cycle priced as a 1800 core-s seed: 42 core-hours at most
    assert "cylinders, outside the domain, its bulk share of the circulation against the base's: 4 runs of 21 " \
           "cycles, as resolved another setting, at most about 42 core-hours" in answer.closes
    # where its seeds record their cycle's cost, a run is one seed and 20 cycles more at that cost:
    # 4 x (1800 + 20 x 700) s = 17.6 core-hours
    _localisation_answer(doc, pd.DataFrame({"setting": [], "core_s": []}), compared, None,
                         [{**probed[0], "high": {**probed[0]["high"], "seed_cycle_core_s": 700.0}}], (4, 21))
    assert "4 runs of 21 cycles, as resolved another setting, about 18 core-hours (fill and settling once a run, " \
           "700 core-s a cycle)" in doc.answers[-1].closes
    # without a probe outside, the answer still asks for such a setting
    _localisation_answer(doc, pd.DataFrame({"setting": [], "core_s": []}), compared, None, [], (4, 21))
    assert doc.answers[-1].closes.startswith("a setting known (at 95%) to lie outside")


def test_a_settings_side_of_the_domains_edge_comes_from_t_on_its_seeds_with_the_interval():
    from analysis.reports.localisation import _domain_edge, _edge_interval

    phi = [24.5, 25.0, 25.5, 25.0]   # mean 25, SE 0.204: 2 phi + phi_w = 92, SE 0.408
    edge, p, side, half = _domain_edge({"phi": 25.0, "phi_w": 42.0, "phi_values": phi})
    se = 2 * np.std(phi, ddof=1) / np.sqrt(4)
    assert edge == 92.0 and p == pytest.approx(2 * stats.t.sf(2.0 / se, 3)) and side == "outside the domain"
    assert half == pytest.approx(stats.t.ppf(0.975, 3) * se) and _edge_interval(edge, half) == " (90.7 to 93.3, 95%)"
    wide = _domain_edge({"phi": 25.0, "phi_w": 42.0, "phi_values": [21.0, 29.0, 25.0]})
    assert wide[2] == "not known to lie on either side" and wide[1] > 0.05
    inside = _domain_edge({"phi": 15.0, "phi_w": 10.0, "phi_values": [14.0, 16.0, 15.0]})
    assert inside[2] == "inside the domain"
    one = _domain_edge({"phi": 25.0, "phi_w": 42.0, "phi_values": [25.0]})
    assert one[2] == "not known (one seed)" and np.isnan(one[3]) and _edge_interval(92.0, one[3]) == ""
