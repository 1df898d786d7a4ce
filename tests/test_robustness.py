"""Robustness maps: grid arithmetic, results as cases finish, --resume, the early stop, the failure
classification, the maps and the envelope (tiny grids, short episodes)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cfpc_mj.cli.robustness import robustness_main
from cfpc_mj.experiments.case import run_case
from cfpc_mj.experiments.robustness import (
    CAUSES,
    Episode,
    FailureWatch,
    Grid,
    GridError,
    build_robust_scenario,
    check_grid,
    classify,
    map_path,
    run_grid,
    write_maps,
)
from cfpc_mj.experiments.store import read_records

#: A short episode: 3 mm above the nominal surface (7 mm to the true one), 0.2 s dwell, 5 mm traverse.
SHORT = Episode(start_height=0.003, dwell=0.2, traverse_length=0.005, slack=0.1)


def tiny(seeds: int = 2, **kw) -> Grid:
    base = dict(controllers=("hfpc",), scenarios=("plane",), sensors=("nrs-6050-d80",), lags=(1,),
                robots=("ideal",), k_e=(2e4,), speeds=(0.02,), seeds=seeds, episode=SHORT)
    return Grid(**{**base, **kw})


def test_grid_size_is_the_product_of_every_dimension():
    g = Grid(controllers=("cfpc", "hfpc"), scenarios=("plane", "slope", "curved"), sensors=("ur-e-builtin", "1.5"),
             lags=(1, 2, 3), robots=("ideal", "ur5e"), k_e=(2e4,), speeds=(0.01, 0.02), seeds=4)
    assert g.size == 2 * 3 * 2 * 3 * 2 * 1 * 2 * 4 == 576
    cases = g.cases()
    assert len(cases) == g.size
    assert len({c.key for c in cases}) == g.size  # every run has its own key
    assert Grid(seeds=(3, 7)).size == Grid(seeds=2).size
    assert Grid().size >= 2000  # the default grid


def test_case_scenario_applies_the_grid_point_and_shortens_the_episode():
    g = tiny(sensors=("ur-e-builtin", "1.5"), robots=("ur5-cb3",), scenarios=("stepped",), k_e=(5e4,))
    a, b = g.cases()[:: g.size // 2][:2]
    sa, sb = build_robust_scenario(a), build_robust_scenario(b)
    assert sa.sensor.profile == "ur-e-builtin" and sa.sensor.lag_ticks == 1
    assert sb.sensor.noise_std()[0] == 1.5
    assert sa.robot.profile == "ur5-cb3" and sa.timing.control_rate == 125.0  # the box's own rate
    assert sa.surface.k_e == 5e4 and sa.path.approach_speed == 0.02
    assert sa.path.s_end - sa.path.s_start == pytest.approx(SHORT.traverse_length)
    assert sa.path.s_start < sa.surface.step_at < sa.path.s_end  # the stepped traverse crosses the step
    assert sa.timing.duration < 2.0


def test_bad_input_is_one_clear_error():
    with pytest.raises(GridError, match="empty"):
        check_grid(tiny(sensors=()))
    with pytest.raises(GridError, match="unknown sensor"):
        check_grid(tiny(sensors=("ati-mini45",)))
    with pytest.raises(GridError, match="unknown robot"):
        check_grid(tiny(robots=("ur10",)))
    with pytest.raises(GridError, match="lag_ticks"):
        check_grid(tiny(lags=(9,)))
    with pytest.raises(GridError, match="unknown grid dimension"):
        check_grid(tiny(), [("lag", "colour")])
    assert robustness_main(tiny(scenarios=("no-such-surface",))) == 2
    assert robustness_main(tiny(controllers=("no-such-controller",))) == 2
    assert robustness_main(tiny(seeds=0)) == 2


@pytest.mark.slow
def test_results_written_as_cases_finish_and_resume_skips_done(tmp_path):
    out = tmp_path / "rob"
    seen: list[int] = []

    def on_result(r):  # the record is in results.jsonl before the next case starts
        seen.append(len(read_records(out / "results.jsonl")))

    run_grid(tiny(seeds=2), out, jobs=1, on_result=on_result)
    assert seen == [1, 2]
    first = read_records(out / "results.jsonl")
    # a kill in the middle of a write leaves a cut line: resume drops it and goes on
    with (out / "results.jsonl").open("a") as f:
        f.write('{"key": "cut')
    starts: list[tuple[int, int]] = []
    run_grid(tiny(seeds=3), out, jobs=1, resume=True, on_start=lambda todo, done: starts.append((todo, done)))
    assert starts == [(1, 2)]  # only seed 2 ran
    recs = read_records(out / "results.jsonl")
    assert [r["key"] for r in recs[:2]] == [r["key"] for r in first]
    assert len(recs) == 3 and len({r["key"] for r in recs}) == 3
    assert json.loads((out / "envelope.json").read_text())["envelope"]["hfpc"]["all"]["n"] == 3


def test_stop_when_ends_the_run_with_its_reason_and_keeps_the_trace():
    from cfpc_mj.loop.runner import run

    scn = build_robust_scenario(tiny().cases()[0])
    full = run(scn, "hfpc")
    never = run(scn, "hfpc", stop_when=lambda trace, n: "")
    assert full.status == never.status == "ok"
    assert np.array_equal(full.trace.buf[: full.trace.n], never.trace.buf[: never.trace.n], equal_nan=True)
    stopped = run(scn, "hfpc", stop_when=lambda trace, n: "enough" if n >= 100 else "", stop_every=10)
    assert (stopped.status, stopped.reason, stopped.trace.n) == ("stopped", "enough", 100)
    assert stopped.trace.meta["stopped_early"] == "enough"
    assert np.array_equal(stopped.trace["f_true"], full.trace["f_true"][:100])  # the same run, cut


def test_failure_watch_stops_a_failing_run_early():
    from cfpc_mj.analysis.metrics import compute_metrics
    from cfpc_mj.loop.runner import run

    scn = build_robust_scenario(tiny().cases()[0])
    watch = FailureWatch(f_d_max=4.0)  # the run pushes 10 N: over 1.5 x 4 N soon after contact
    res = run(scn, "hfpc", stop_when=watch, stop_every=5)
    assert res.status == "stopped" and watch.cause == "peak" and res.reason.startswith("peak force")
    n_full = int(round(scn.timing.duration * scn.timing.control_rate))
    assert 0 < res.trace.n < n_full
    m = compute_metrics(res.trace, res.status)
    assert m.status == "stopped" and m.peak_force_n > 6.0  # the truncated trace shows the failure
    failed, cause, causes = classify(res.status, m.__dict__, 4.0, watch.cause)
    assert failed and cause == "peak" and "peak" in causes


def test_a_grid_point_run_classifies_a_failure_with_its_cause():
    # 50 mm/s onto a 10x stiffer surface: the impact peaks far over 1.5 x 10 N
    case = tiny(speeds=(0.05,), k_e=(2e5,)).cases()[0]
    r = run_case(case)  # the one run path; RobustCase's hooks add the early stop and the classification
    assert r.failed and r.cause in CAUSES and r.cause != "error"
    assert r.stopped_at is not None and r.stopped_at < r.sim_time
    rec = r.to_record()
    assert rec["key"] == case.key and rec["cause"] == r.cause and rec["case"]["speed"] == 0.05


def test_classify_every_cause():
    ok = {"peak_force_n": 10.1, "contact_losses": 0, "overshoot_pct": 1.0, "t_first_contact": 0.5}
    assert classify("ok", ok, 10.0) == (False, "", [])
    assert classify("ok", {**ok, "peak_force_n": 15.5}, 10.0)[1] == "peak"
    assert classify("ok", {**ok, "contact_losses": 2}, 10.0)[1] == "contact_lost"
    assert classify("ok", {**ok, "overshoot_pct": 2.5}, 10.0)[1] == "overshoot"
    assert classify("ok", {**ok, "t_first_contact": math.nan, "overshoot_pct": math.nan}, 10.0)[1] == "no_contact"
    assert classify("unstable", {**ok, "peak_force_n": 130.0}, 10.0)[2] == ["unstable", "peak"]
    assert classify("failed", None, 10.0) == (True, "error", ["error"])
    # the cause reached first in time leads, whatever the priority
    assert classify("stopped", {**ok, "overshoot_pct": 3.0}, 10.0, "overshoot")[1] == "overshoot"


def test_maps_and_envelope_are_written(tmp_path):
    g = tiny(controllers=("cfpc", "hfpc"), sensors=("nrs-6050-d80", "ur-e-builtin"), lags=(1, 3), seeds=2)
    recs = []
    for c in g.cases():
        bad = c.sensor == "ur-e-builtin" and (c.label == "cfpc" or c.lag == 3)
        recs.append({"key": c.key, "failed": bad, "cause": "contact_lost" if bad else "", "status": "ok"})
    last_hfpc_lag3 = max(i for i, c in enumerate(g.cases()) if c.label == "hfpc" and c.lag == 3)
    del recs[last_hfpc_lag3]  # a case not finished: its cells show fewer runs
    recs.append({"key": "not/in/this/grid#seed0", "failed": True, "cause": "peak"})  # another grid's: ignored
    env = write_maps(recs, g, tmp_path, [("lag", "sensor")])
    assert env["cfpc"]["by"]["sensor"]["ur-e-builtin"] == {
        "n": 4, "failed": 4, "rate": 1.0, "causes": {**dict.fromkeys(CAUSES, 0), "contact_lost": 4}}
    assert env["hfpc"]["by"]["lag"]["3 ticks"]["n"] == 3  # one hfpc lag-3 run missing
    for ctrl in ("cfpc", "hfpc"):
        png = map_path(tmp_path, ctrl, "lag", "sensor")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "envelope.md").read_text()
    assert "| sensor | ur-e-builtin | 100.0 % (4) |" in md
    assert "## cfpc: causes" in md and "contact_lost" in md
    assert json.loads((tmp_path / "envelope.json").read_text())["grid"]["size"] == g.size
