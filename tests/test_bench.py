"""The benchmark matrix and its CI gate: compare() semantics, failed cases, results written as they come.

Runs are kept short (5 s simulated, 1 surface x 1 profile x 2 controllers x 1 seed) and in-process
(jobs=1) so that the monkeypatched run is seen and the whole file stays well under 30 s.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from cfpc_mj.analysis.gate import load_rules
from cfpc_mj.experiments import bench
from cfpc_mj.experiments.bench import Case, Tolerance, compare, matrix


def _cell(ctrl: str, os_n: float, os_pct: float, settle: float, rmse: float, failed=()) -> dict:
    def m(v: float) -> dict:
        return {"mean": v, "std": 0.0, "values": [v]}

    return {"surface": "plane", "profile": "constant", "controller": ctrl, "param": None, "value": None,
            "seeds": [0], "n": 1, "n_ok": 1 - len(failed), "failed": list(failed),
            "metrics": {"overshoot_n": m(os_n), "overshoot_pct": m(os_pct), "settling_time": m(settle),
                        "rmse": m(rmse)}}


def _summary() -> dict:
    return {"version": 1, "meta": {}, "cells": {
        "plane/constant/hfpc": _cell("hfpc", 0.03, 0.3, 0.34, 0.07),
        "plane/constant/cfpc": _cell("cfpc", 0.01, 0.1, 0.39, 0.07),
        "slope/constant/hfpc": _cell("hfpc", 0.04, 0.4, 0.26, 0.06) | {"surface": "slope"},
        "slope/constant/cfpc": _cell("cfpc", 0.01, 0.1, 0.25, 0.05) | {"surface": "slope"},
    }}


def test_compare_passes_on_identical(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    p.write_text(json.dumps(_summary()))
    ok, rows, msgs = compare(p, p, 0.1)
    assert ok, msgs
    assert len(rows) == 4 * len(bench.GATED_METRICS)
    assert all(r["status"] == "ok" for r in rows)


@pytest.mark.parametrize("metric,value", [("overshoot_n", 0.5), ("settling_time", 0.8), ("rmse", 0.5),
                                          ("settling_time", None)])
def test_compare_fails_on_one_worse_cell(metric: str, value: float | None) -> None:
    base = _summary()
    new = copy.deepcopy(base)
    new["cells"]["slope/constant/hfpc"]["metrics"][metric]["mean"] = value
    ok, rows, msgs = compare(base, new, 0.1)
    assert not ok
    bad = [r for r in rows if r["status"] == "regressed"]
    assert [(r["cell"], r["metric"]) for r in bad] == [("slope/constant/hfpc", metric)]


def test_compare_fails_when_a_metric_is_defined_in_fewer_seeds() -> None:
    """Means are over the seeds where a metric is defined: two seeds that stop settling must not make
    a cell look better (mean 0.3 s over one seed against 0.4 s over three)."""
    base = _summary()
    base["cells"]["plane/constant/cfpc"]["metrics"]["settling_time"] = {"mean": 0.4, "std": 0.08,
                                                                        "values": [0.3, 0.4, 0.5]}
    new = copy.deepcopy(base)
    new["cells"]["plane/constant/cfpc"]["metrics"]["settling_time"] = {"mean": 0.3, "std": 0.0,
                                                                       "values": [0.3, None, None]}
    ok, rows, msgs = compare(base, new, 0.1)
    assert not ok
    assert any("defined in 1 seed(s), baseline 3" in m for m in msgs)
    assert compare(base, base, 0.1)[0]


def test_tolerance_is_relative_plus_floor() -> None:
    tol = Tolerance(rel=0.1)
    assert tol.limit("rmse", 1.0) == pytest.approx(1.0 * 1.1 + 0.05)
    base = _summary()
    new = copy.deepcopy(base)
    new["cells"]["plane/constant/hfpc"]["metrics"]["rmse"]["mean"] = 0.07 * 1.1 + 0.049  # within
    assert compare(base, new, tol)[0]
    new["cells"]["plane/constant/hfpc"]["metrics"]["rmse"]["mean"] = 0.07 * 1.1 + 0.051  # beyond
    assert not compare(base, new, tol)[0]


def test_compare_fails_on_missing_cell() -> None:
    base = _summary()
    new = copy.deepcopy(base)
    del new["cells"]["plane/constant/cfpc"]
    ok, rows, msgs = compare(base, new)
    assert not ok
    assert any("missing cell plane/constant/cfpc" in m for m in msgs)


def test_compare_cfpc_overshoot_gate() -> None:
    """The committed rules (benchmarks/gate.yaml) on a summary, with a huge regression tolerance."""
    rules = load_rules(Path(__file__).resolve().parent.parent / "benchmarks" / "gate.yaml", rel=10.0)
    base = _summary()
    # every rule must match a cell: the robust variant's, here and in the UR5e's world beside HFPC
    base["cells"]["plane/constant/cfpc-robust"] = _cell("cfpc-robust", 0.01, 0.1, 0.4, 0.07)
    for c in ("hfpc", "cfpc-robust"):
        base["cells"][f"plane-ur5e/constant/{c}"] = _cell(c, 0.5, 5.0, 0.5, 0.2) | {"surface": "plane-ur5e"}
    for surface in ("plane", "slope"):  # UR's force_mode, tuned: CFPC must be no worse than it
        base["cells"][f"{surface}/constant/ur-force-mode-tuned"] = (_cell("ur-force-mode-tuned", 3.7, 37.0, 1.0, 2.6)
                                                                   | {"surface": surface})
    ok, _, msgs = compare(base, base, rules)
    assert ok, msgs
    # every rule is listed with its verdict; the naive-HFPC rule checks nothing where there is none
    assert len([m for m in msgs if m.startswith("PASS rule")]) == len(rules.rules) == 6
    assert any("hfpc-naive" in m and "0 cell(s) checked" in m for m in msgs)
    # CFPC a little above careful HFPC, within the 0.2 N noise floor: passes
    new = copy.deepcopy(base)
    new["cells"]["plane/constant/cfpc"]["metrics"]["overshoot_n"]["mean"] = 0.2
    assert compare(base, new, rules)[0]
    # beyond HFPC + 0.2 N: fails even though the regression tolerance is huge
    new["cells"]["plane/constant/cfpc"]["metrics"]["overshoot_n"]["mean"] = 0.3
    ok, _, msgs = compare(base, new, rules)
    assert not ok and any("> hfpc" in m for m in msgs)
    assert compare(base, new, Tolerance(rel=10.0))[0]  # without rules the gate names no controller
    # overshoot_pct over 2 %: fails
    new = copy.deepcopy(base)
    new["cells"]["plane/constant/cfpc"]["metrics"]["overshoot_pct"]["mean"] = 2.5
    assert not compare(base, new, rules)[0]
    # worse than HFPC-naive: fails
    new = copy.deepcopy(base)
    new["cells"]["plane/constant/hfpc-naive"] = _cell("hfpc-naive", 0.005, 0.05, 0.3, 0.1)
    ok, _, msgs = compare(base, new, rules)
    assert not ok and any("> hfpc-naive" in m for m in msgs)


def test_failed_case_is_reported_and_the_rest_completes(tmp_path: Path, monkeypatch) -> None:
    from cfpc_mj.experiments import case as case_mod

    real = case_mod._run_one

    def flaky(scn, ctrl, profile, **options):
        if ctrl.name == "hfpc":
            raise RuntimeError("simulated crash")
        return real(scn, ctrl, profile, **options)

    monkeypatch.setattr(case_mod, "_run_one", flaky)
    cases = matrix(["plane"], ["constant"], ["hfpc", "cfpc"], 1, duration=5.0)
    cases.append(Case("no-such-surface", "constant", "cfpc", 0, 5.0))  # impossible scenario
    summary = bench.bench(cases, tmp_path, jobs=1)
    lines = [json.loads(x) for x in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert len(lines) == 3  # every case written, failures included
    by = {r["cell"]: r for r in lines}
    assert by["plane/constant/hfpc"]["status"] == "failed"
    assert "simulated crash" in by["plane/constant/hfpc"]["reason"]
    assert by["no-such-surface/constant/cfpc"]["status"] == "failed"
    assert "unknown scenario" in by["no-such-surface/constant/cfpc"]["reason"]
    assert by["plane/constant/cfpc"]["status"] == "ok"
    cells = summary["cells"]
    assert cells["plane/constant/hfpc"]["failed"][0]["reason"].endswith("simulated crash")
    assert cells["plane/constant/cfpc"]["n_ok"] == 1
    assert cells["plane/constant/cfpc"]["metrics"]["overshoot_n"]["mean"] is not None
    assert (tmp_path / "summary.md").read_text().count("simulated crash") == 1
    assert (tmp_path / "comparison.png").stat().st_size > 0
    # the gate sees the failed cell: its metrics are undefined and it has new failures
    base = copy.deepcopy(summary)
    base["cells"]["plane/constant/hfpc"] = _cell("hfpc", 0.03, 0.3, 0.34, 0.07)
    ok, _, msgs = compare(base, summary, 0.5)
    assert not ok and any("failed case" in m for m in msgs)


def test_unstable_case_is_failed_in_summary(monkeypatch) -> None:
    # a force limit below the desired force: the run stops 'unstable' and the summary says why
    case = Case("plane", "constant", "cfpc", 0, 5.0)
    scn = bench.build_scenario(case)
    low = type(scn).model_validate({**scn.model_dump(), "safety": {"force_limit": 3.0}})
    from cfpc_mj.experiments import case as case_mod

    monkeypatch.setattr(case_mod, "build_scenario", lambda c: low)  # what Case.make_scenario builds
    r = bench.run_case(case)
    assert r.status == "unstable" and "safety limit" in r.reason
    s = bench.summarize([r])
    assert s["cells"]["plane/constant/cfpc"]["failed"][0]["status"] == "unstable"
    assert s["cells"]["plane/constant/cfpc"]["metrics"]["rmse"]["values"] == [None]


def test_sweep_cells_and_determinism(tmp_path: Path) -> None:
    c = Case("plane", "constant", "cfpc", 1, 4.5, "lam", 2.0)  # 4.5 s: the traverse begins at ~4 s
    assert c.cell == "plane/constant/cfpc/lam=2"
    assert bench.build_controller(c, bench.build_scenario(c)).params().lam == 2.0
    c2 = Case("plane", "constant", "cfpc", 1, 3.0, "control_rate", 125.0)
    assert bench.build_scenario(c2).timing.control_rate == 125.0
    with pytest.raises(ValueError, match="unknown parameter 'bogus'"):
        bench.sweep("bogus", [1.0], tmp_path)
    a, b = bench.run_case(c), bench.run_case(c)
    assert a.status == "ok" and json.dumps(a.metrics) == json.dumps(b.metrics)  # NaN-safe equality


def test_ray_missing_gives_clear_error() -> None:
    try:
        import ray  # noqa: F401
    except ImportError:
        with pytest.raises(bench.RayUnavailable, match="optional Ray extra"):
            bench.execute([Case("plane", "constant", "cfpc", 0, 1.0)], ray="auto")
    else:
        pytest.skip("ray is installed")


@pytest.mark.slow
def test_pool_matches_in_process(tmp_path: Path) -> None:
    """Determinism across processes: the same case gives the same metrics in the pool and alone."""
    cases = matrix(["plane"], ["constant"], ["hfpc", "cfpc"], 1, duration=4.5)  # reaches the traverse: ok
    from cfpc_mj.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    store.open(resume=False)
    pooled = bench.execute(cases, jobs=2, store=store)
    assert sorted(r["key"] for r in store.read()) == sorted(c.key for c in cases)  # each appended as it finished
    alone = [bench.run_case(c) for c in cases]
    assert [r.case for r in pooled] == cases
    for p, a in zip(pooled, alone, strict=True):
        assert p.status == a.status == "ok"
        assert json.dumps(p.metrics) == json.dumps(a.metrics)
    assert len((tmp_path / "results.jsonl").read_text().splitlines()) == 2


@pytest.mark.slow
def test_ray_local_matches_in_process(tmp_path: Path) -> None:
    """With the optional Ray extra: the same cases on a local Ray instance give the same metrics."""
    ray = pytest.importorskip("ray")
    cases = matrix(["plane"], ["constant"], ["hfpc", "cfpc"], 1, duration=4.5)  # reaches the traverse: ok
    try:
        on_ray = bench.execute(cases, ray="local")
    finally:
        ray.shutdown()
    alone = [bench.run_case(c) for c in cases]
    key = {r.case: json.dumps(r.metrics) for r in alone}
    assert len(on_ray) == len(cases)
    for r in on_ray:
        assert r.status == "ok"
        assert json.dumps(r.metrics) == key[r.case]


@pytest.mark.slow  # draws a 1000-case figure
def test_sweep_plot_stays_one_page_for_a_thousand_cases(tmp_path: Path) -> None:
    """A sweep's plot is metric against value: its size does not grow with the number of cells."""
    cells = {}
    for i, v in enumerate(1.5 ** k for k in range(250)):  # 250 values x 4 cells = 1000 cases
        for surf in ("plane", "slope"):
            for ctrl in ("hfpc", "cfpc"):
                c = _cell(ctrl, 0.01 * (i % 7), 0.1, 0.3 + 0.001 * i, 0.05) | {"surface": surf}
                cells[f"{surf}/constant/{ctrl}/beta={v:g}"] = c | {"param": "beta", "value": v}
    path = bench.plot_summary({"version": 1, "meta": {}, "cells": cells}, tmp_path / "comparison.png")
    import matplotlib.image as mpimg

    h, w = mpimg.imread(path).shape[:2]
    assert w <= 1000 and h <= 1100
