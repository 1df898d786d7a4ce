"""The docs' results tables are generated from the committed data (benchmarks/write_tables.py, issue 24):
the committed pages are up to date with the committed JSON, and each generator renders what it is given
(a small hand-made input per table, so a generator that ignores its input or reads another file fails)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "write_tables.py"


def _module():
    spec = importlib.util.spec_from_file_location("write_tables", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


wt = _module()


def _lines(text: str) -> list[str]:
    return text.splitlines()


def test_committed_tables_are_up_to_date():
    r = subprocess.run([sys.executable, str(SCRIPT), "--check"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr + r.stdout
    assert "up to date" in r.stdout


def test_every_table_has_its_markers_and_its_data():
    for name, (page, data, fn) in wt.TABLES.items():
        text = (ROOT / page).read_text(encoding="utf-8")
        assert f"<!-- {name}:start -->" in text and f"<!-- {name}:end -->" in text, (name, page)
        assert (ROOT / data).is_file(), (name, data)
        assert callable(fn)


def test_render_replaces_only_between_the_markers():
    page = "before\n<!-- t:start -->\nold\n<!-- t:end -->\nafter\n"
    assert wt.render(page, "t", "new") == "before\n<!-- t:start -->\nnew\n<!-- t:end -->\nafter\n"
    empty = "<!-- t:start -->\n<!-- t:end -->\n"
    assert wt.render(empty, "t", "x") == "<!-- t:start -->\nx\n<!-- t:end -->\n"
    with pytest.raises(SystemExit):
        wt.render("no markers", "t", "x")


def _metric(values):
    fin = [v for v in values if v is not None]
    return {"mean": sum(fin) / len(fin) if fin else None, "std": 0.0, "values": list(values)}


def _cell(surface, controller, *, profile="constant", n_ok=2, failed=(), **metrics):
    base = {"overshoot_pct": [1.0, 2.0], "peak_force_n": [11.0, 12.34], "settling_time": [0.5, None],
            "rmse": [0.1, 0.3], "contact_losses": [1.0, 2.0], "tangential_max": [0.001, 0.0025]}
    base.update(metrics)
    return (f"{surface}/{profile}/{controller}",
            {"surface": surface, "profile": profile, "controller": controller, "param": None, "value": None,
             "seeds": [0, 1], "n": 2, "n_ok": n_ok, "failed": list(failed),
             "metrics": {k: _metric(v) for k, v in base.items()}})


def _baseline():
    unstable = [{"seed": 0, "status": "unstable", "reason": "x"}, {"seed": 1, "status": "unstable", "reason": "x"}]
    cells = dict([
        # stored in another order than the matrix's: the tables follow bench.DEFAULT_SURFACES / _CONTROLLERS
        _cell("slope", "cfpc", n_ok=0, failed=unstable, overshoot_pct=[None, None], peak_force_n=[None, None],
              settling_time=[None, None], rmse=[None, None], contact_losses=[None, None],
              tangential_max=[None, None]),
        _cell("slope", "hfpc", n_ok=1, failed=[{"seed": 1, "status": "degraded", "reason": "peak"}]),
        _cell("plane", "cfpc", overshoot_pct=[0.2, 0.4], peak_force_n=[10.04, 10.26]),
        _cell("plane", "hfpc"),
        _cell("plane", "hfpc", profile="variable", overshoot_pct=[99.0, 99.0]),  # not in the tables
    ])
    return {"version": 1, "meta": {}, "cells": cells}


def test_results_table_one_row_per_scenario_in_the_matrix_order():
    lines = _lines(wt.results_table(_baseline()))
    assert lines[0] == "| scenario | hfpc | cfpc |"
    assert lines[2] == "| plane | 1.5 % · 12.3 N | 0.3 % · 10.3 N |"
    assert lines[3] == "| slope | 1.5 % · 12.3 N · **1/2 ok** | **0/2 ok** (2 unstable) |"
    assert len(lines) == 4


def test_results_full_every_column():
    lines = _lines(wt.results_full(_baseline()))
    assert lines[2] == "| plane | hfpc | 2/2 | 1.5 | 12.3 | 0.50 | 0.20 | 3 | 2.5 |"
    assert lines[3] == "| plane | cfpc | 2/2 | 0.3 | 10.3 | 0.50 | 0.20 | 3 | 2.5 |"
    assert lines[4] == "| slope | hfpc | **1/2** | 1.5 | 12.3 | 0.50 | 0.20 | 3 | 2.5 |"
    assert lines[5] == "| slope | cfpc | **0/2** | n/a | n/a | n/a | n/a | n/a | n/a |"
    assert len(lines) == 6


def _speed():
    def result(rate, rtf, cop):
        return {"control_rate": rate, "rtf": rtf, "n_sub": 2, "us_per_tick": {"physics_mj_step": 50.4, "sensing": 3.6},
                "physics_us": 60.2, "control_us": 30.0, "control_over_physics": cop, "bare_mj_step_us": 5.55,
                "bare_rtf": 180.2, "full_over_bare": 3.04, "contact_mj_step_us": 7.01, "physics_ceiling_rtf": 140.6,
                "budget_50x_us": 90.4, "api_us": {"total": 1.234}, "api_fraction": 0.0456}
    return {"targets": {"rtf_500hz_min": 50.0, "control_over_physics_max": 1.0},
            "results": [result(100.0, 80.4, 0.5), result(500.0, 55.5, 1.25)]}


def test_speed_table_and_targets():
    lines = _lines(wt.speed_table(_speed()))
    assert lines[0] == "| µs per control tick | 100 Hz | 500 Hz |"
    assert lines[2] == "| physics_mj_step (n_sub steps + sensor model) | 50 | 50 |"
    assert lines[3] == "| sensing | 4 | 4 |"
    assert "| **real-time factor of the full loop** | **80x** | **56x** |" in lines
    assert "| **control side / physics** | **0.50** | **1.25** |" in lines
    assert "| **controller API's share of the tick** (issue 10: at most 5%) | **4.6%** | **4.6%** |" in lines
    ceiling = wt.speed_ceiling(dict(_speed(), physics_dt=0.002))
    assert "(`mj_step`, physics dt 2 ms) costs 7.0 µs at 100 Hz, 7.0 µs at 500 Hz" in ceiling
    assert "caps the loop at 141x at 100 Hz, 141x at 500 Hz" in ceiling
    assert "50x real time leaves 90 µs a tick at 100 Hz" in ceiling
    assert ceiling.endswith("against `mj_step` alone the control side is 0.60x at 100 Hz, 0.60x at 500 Hz.")
    targets = wt.speed_targets(_speed())
    assert "0.50 at 100 Hz (met); 1.25 at 500 Hz (**not met**)" in targets
    assert "At least 50x real time at 500 Hz: 56x (met)." in targets


def test_gym_speed():
    data = {"scenario": "slope", "duration": 2.0, "control_rate": 250.0, "gymnasium": "9.9",
            "reps": [{"run_tick": 50.0, "ratio": 1.01}, {"run_tick": 70.4, "ratio": 1.3}],
            "ratio_median": 1.05, "ratio_made_median": 1.111, "target": 1.2}
    text = wt.gym_speed(data)
    assert text.startswith("Measured here (slope, 250 Hz, 2 s, 2 repetitions, median")
    assert "**env.step / run tick = 1.05x** (target ≤ 1.2x)" in text
    assert "1.11x. Per repetition the ratio ranged 1.01–1.30x (a run tick 50–70 µs)." in text


def test_ray_speed():
    def run(wall, first, case, load):
        return {"wall_s": wall, "first_result_s": first, "mean_case_wall_s": case, "load_before": load,
                "load_after": load}
    data = {"cases": 8, "pool_jobs": 2, "ray_nodes": "a head of 2 CPUs", "mean_case_wall_s": 4.0,
            "cases_per_s": {"pool": 0.4, "ray": 0.5}, "steady_overhead_per_case_s": {"pool": 0.01, "ray": 0.03},
            "ray_steady_overhead_pct_of_case": 0.5, "metrics_identical": False,
            "runs": {"pool": [run(20.0, 5.0, 3.0, 2.0), run(30.0, 6.0, 4.0, 3.0)],
                     "ray": [run(10.0, 7.0, 2.0, 4.0), run(12.0, 9.0, 2.5, 5.0)]}}
    lines = _lines(wt.ray_speed(data))
    assert lines[0] == "| 2 runs each | pool (`--jobs 2`) | Ray (a head of 2 CPUs) |"
    assert "| wall time of the 8 cases (s, range) | 20–30 | 10–12 |" in lines
    assert "| cases per second (median) | 0.40 | 0.50 |" in lines
    assert lines[-1].startswith("Ray's steady-state cost: +20 ms per case, **0.5 % of a default case** (4.0 s")
    assert lines[-1].endswith("load average 2–5; metrics identical in all 4 runs: **no**.")


def _env(rate, n=10):
    return {"n": n, "failed": round(rate * n), "rate": rate,
            "causes": {"unstable": 1, "error": 0, "peak": 2, "contact_lost": 3, "overshoot": 4, "no_contact": 5}}


def test_robustness_headline():
    data = {"grid": {"controllers": ["b", "a"]},
            "envelope": {c: {"all": _env(r), "by": {"sensor": {"nrs-6050-d80": _env(r / 2)}}}
                         for c, r in (("a", 0.5), ("b", 0.25))}}
    lines = _lines(wt.robustness_headline(data))
    assert lines[0] == "| | b | a |"
    assert lines[2] == "| all (runs) | 25.0 % (10) | 50.0 % (10) |"
    assert lines[3] == "| first cause: peak over 1.5 f_d / overshoot over 2 % | 2 / 4 | 2 / 4 |"
    assert lines[4] == "| first cause: contact lost / no contact / unstable / error | 3 / 5 / 1 / 0 | 3 / 5 / 1 / 0 |"
    assert lines[5] == "| nrs-6050-d80 (the paper's sensor) | 12.5 % | 25.0 % |"
    assert len(lines) == 6  # the other headline rows are not in this envelope


def test_false_triggers_at_todays_setting():
    setting = {"factor": 1.0, "hold": 3, "false_triggers": 4, "delay_median": 0.0301, "delay_max": 0.05}
    other = dict(setting, hold=5, false_triggers=99)
    data = {"today": {"hold_ticks": 3}, "free_space_s": 7200.0, "episodes": 100, "episode_s": 72.0, "wall_s": 12.3,
            "free_space_approach_s": 71.5,
            "sensors": {"s1": {"threshold_today_n": 2.0, "filtered_noise_std_n": 0.25,
                               "largest_free_space_f_meas_n": 2.5, "margin_n": -0.5, "margin_sigmas": -2.0,
                               "settings": [other, setting]}}}
    lines = _lines(wt.false_triggers(data))
    assert lines[2] == "| s1 | 2.00 N | 0.250 N | 2.50 N (-0.50 N, -2.0 σ) | 2 | 30 / 50 ms |"
    assert lines[-1].endswith("2 h of free space per profile (100 episodes of 72 s: the zeroing hold, then 71.5 s "
                              "of approach), 12 s wall.")


def test_noise_lag_must_hold():
    def r(peak_over=0, lost=0, peak=10.04, lag=1.25):
        return {"runs": 20, "peak_over": peak_over, "contact_lost": lost, "unstable": 0, "max_peak_n": peak,
                "max_lag_mm": lag, "cells": {}}
    data = {"cfpc/slope-ur5e": r(3, 1, 16.0), "cfpc/plane-ur5e": r(), "hfpc/plane-ur5e": r(peak=11.0)}
    lines = _lines(wt.noise_lag_must_hold(data))
    assert lines[0] == "| controller | plane-ur5e | slope-ur5e |"
    assert lines[2] == "| hfpc | pass (≤ 11.0 N; lag ≤ 1.2 mm) | – |"
    assert lines[3] == ("| cfpc | pass (≤ 10.0 N; lag ≤ 1.2 mm) | 3/20 over 1.5 f_d, 1/20 lost contact "
                        "(≤ 16.0 N; lag ≤ 1.2 mm) |")


def test_speed_matrix():
    meta = {"n_cases": 40, "n_resumed": 0, "jobs": 3, "ray": None, "wall_time_s": 124.0}
    assert wt.speed_matrix({"meta": meta}) == ("The default matrix (`benchmarks/baseline.json`'s run): 40 cases in "
                                              "124 s wall with `--jobs 3` (3.10 s a case).")


def _ur5e_baseline():
    unstable = [{"seed": 0, "status": "unstable", "reason": "x"}, {"seed": 1, "status": "degraded", "reason": "x"}]
    cells = dict([
        _cell("slope-ur5e", "cfpc", n_ok=0, failed=unstable, overshoot_pct=[40.0, 50.0], peak_force_n=[None, 30.04]),
        _cell("plane-ur5e", "cfpc", settling_time=[None, None]),
        _cell("plane-ur5e", "hfpc", overshoot_pct=[3.0, 5.0], contact_losses=[0.0, 0.0]),
        _cell("plane", "hfpc", overshoot_pct=[99.0, 99.0]),  # not a -ur5e scenario: not in the tables
    ])
    return {"version": 1, "meta": {}, "cells": cells}


def test_world_profiles_table_and_summary():
    lines = _lines(wt.world_profiles(_ur5e_baseline()))
    assert lines[0].startswith("| scenario | controller | ok / seeds | overshoot true (%) | peak (N) |")
    assert lines[2] == "| plane-ur5e | hfpc | 2/2 | 4.0 | 12.3 | 0.50 (1/2) | 0.20 | 0 |"
    assert lines[3] == "| plane-ur5e | cfpc | 2/2 | 1.5 | 12.3 | n/a (0/2) | 0.20 | 3 |"
    assert lines[4] == "| slope-ur5e | cfpc | **0/2** (1 unstable) | 45.0 | 30.0 | 0.50 (1/2) | 0.20 | 3 |"
    assert len(lines) == 5
    summary = _lines(wt.world_profiles_summary(_ur5e_baseline()))
    assert summary == [
        "- **hfpc**: 2/2 seeds ok; mean overshoot 4.0–4.0 % by scenario; largest peak 12.3 N (plane-ur5e); "
        "contact losses 0.",
        "- **cfpc**: 2/4 seeds ok; mean overshoot 1.5–45.0 % by scenario; largest peak 30.0 N (slope-ur5e); "
        "contact losses 6; 1 unstable."]


def test_surfaces_controllers_only_the_free_form_scenarios():
    data = _ur5e_baseline()
    data["cells"].update(dict([_cell("blade", "cfpc"), _cell("complex", "hfpc")]))
    lines = _lines(wt.surfaces_controllers(data))
    assert [ln.split(" | ")[0:2] for ln in lines[2:]] == [["| complex", "hfpc"], ["| blade", "cfpc"]]


def test_facets_tables_leave_out_the_reference():
    data = {"blade": {"a": [{"facet_mm": 0.5, "ripple_rms_n": 0.0, "chord_sag_um": 0.09},
                            {"facet_mm": 2.0, "ripple_rms_n": 0.01234, "chord_sag_um": 1.43},
                            {"facet_mm": 16.0, "ripple_rms_n": 0.3, "chord_sag_um": 91.4}],
                      "b": [{"facet_mm": 0.5, "ripple_rms_n": 0.0, "chord_sag_um": 0.09},
                            {"facet_mm": 2.0, "ripple_rms_n": 0.02, "chord_sag_um": 1.43}]},
            "casting": {"a": [{"spacing_mm": 1.0, "ripple_rms_n": 0.0}, {"spacing_mm": 4.0, "ripple_rms_n": 0.1}]}}
    assert _lines(wt.facets_blade(data)) == [
        "| blade facet (mm) | 2 | 16 |", "|---|---|---|",
        "| chord sag Δ²/(8R), R = 0.35 m (um) | 1.4 | 91 |",
        "| ripple, a (N rms) | 0.012 | 0.300 |", "| ripple, b (N rms) | 0.020 | n/a |"]
    assert _lines(wt.facets_casting(data)) == ["| casting spacing (mm) | 4 |", "|---|---|",
                                               "| ripple, a (N rms) | 0.100 |"]


def test_run_meta_lines():
    meta = {"n_cases": 30, "n_run_now": 10, "n_resumed": 20, "jobs": 2, "ray": None, "wall_time_s": 90.4,
            "interrupted": False}
    assert wt.robustness_run({"meta": meta}) == ("The run behind these files (`envelope.json`'s meta): 10 runs run "
                                                 "now and 20 resumed (30 in all), 90 s wall (1.5 min) with `--jobs 2`.")
    grid = {"controllers": ["a"], "scenarios": ["s", "t"], "sensors": ["1"], "lags": [1, 2, 3], "seeds": [0, 1]}
    meta = dict(meta, n_cases=12, n_run_now=12, n_resumed=0, jobs=1, ray="auto", interrupted=True)
    assert wt.noise_lag_run({"grid": grid, "meta": meta}) == (
        "The run (`benchmarks/noise-lag/envelope.json`'s meta): 12 runs (1 controllers × 2 scenarios × 1 noise σ × "
        "3 lags × 2 seeds), 90 s wall (1.5 min) with `--jobs 1`, Ray auto (**interrupted**).")


def test_leaderboard_summary_names_the_leader_its_failures_and_the_overlaps():
    iv = lambda m, lo, hi: {"mean": m, "lo": lo, "hi": hi}  # noqa: E731
    rows = [{"controller": "a", "rank": 1, "beaten_by": [], "failure_rate": iv(0.1, 0.0, 0.3),
             "overshoot_pct": iv(0.5, 0.4, 0.6), "rmse": iv(0.2, 0.1, 0.3)},
            {"controller": "b", "rank": 2, "beaten_by": ["a"], "failure_rate": iv(0.2, 0.1, 0.4),
             "overshoot_pct": iv(0.9, 0.8, 1.0), "rmse": iv(0.3, 0.2, 0.4)},
            {"controller": "c", "rank": 3, "beaten_by": ["a", "b"], "failure_rate": iv(1.0, 1.0, 1.0),
             "overshoot_pct": iv(9.0, 8.0, 10.0), "rmse": iv(3.0, 2.0, 4.0)}]
    cells = [{"failed": True, "cause": "peak", "status": "degraded"}] * 3 + \
        [{"failed": True, "cause": "overshoot", "status": "ok"}]
    data = {"worlds": {"w": {"rows": rows, "cells": cells}}, "refused": {"x": "tuned on the test split"},
            "protocol": {"test_split": {"scenarios": {"w": ["s1", "s2"]}, "seeds": [0, 1, 2]}}}
    text = wt.leaderboard_summary(data)
    assert "**w** (2 scenarios x 3 seeds, 3 controllers): rank 1 **a**: 10 % of its runs failed" in text
    assert "overshoot 0.50 %" in text and "range 10-100 %" in text and "on peak (3 of 4)" in text
    assert "intervals of 1 others overlap" in text and "Not ranked: x (tuned on the test split)" in text
