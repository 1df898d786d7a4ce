"""Honest verdicts (issue 25): a run that never touches the part is not `ok` (run, bench, the gate), a
gate rule that matches nothing fails and every rule is listed, and a controller that raises is shown
with its file, line and traceback."""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml
from typer.testing import CliRunner

from cfpc_mj.analysis.gate import GateError, load_rules
from cfpc_mj.cli.main import EXIT_NO_CONTACT, EXIT_UNSTABLE, app
from cfpc_mj.experiments import bench
from cfpc_mj.experiments.bench import Case, compare
from cfpc_mj.resources import repo_root, scenarios_dir

cli = CliRunner()
ROOT = repo_root()


def _plane(tmp_path: Path, folder: str, k_e: float) -> Path:
    """A copy of scenarios/plane.yaml with another true stiffness, as tmp_path/folder/my_cell.yaml."""
    raw = yaml.safe_load((scenarios_dir() / "plane.yaml").read_text())
    raw["surface"]["k_e"] = k_e
    path = tmp_path / folder / "my_cell.yaml"
    path.parent.mkdir(parents=True)
    path.write_text(yaml.safe_dump(raw))
    return path


def test_a_run_that_never_touches_is_no_contact_exit_5(tmp_path):
    """k_e: 20 N/m (meant 20000): the tool sinks through the plate at 0.5 N, contact never detected."""
    cell = _plane(tmp_path, "typo", 20.0)
    out = tmp_path / "run"
    r = cli.invoke(app, ["run", str(cell), "--out", str(out)])
    assert r.exit_code == EXIT_NO_CONTACT == 5, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "no-contact"
    assert "no contact" in m["status_reason"] and "never over the contact level 1 N" in m["status_reason"]
    assert "no contact" in r.output and "Traceback" not in r.output
    # the metrics table has a status row (run and show)
    assert re.search(r"│ status +│ +no-contact │", r.output)
    shown = cli.invoke(app, ["show", str(out)])
    assert shown.exit_code == 0 and "no-contact" in shown.output


def test_contact_too_late_for_the_traverse_is_no_contact(tmp_path):
    """Plane: contact at ~2.5 s, dwell 1.5 s: a 3 s run never begins its traverse; a 2 s one never touches."""
    out = tmp_path / "late"
    r = cli.invoke(app, ["run", "plane", "--duration", "3", "--out", str(out)])
    assert r.exit_code == EXIT_NO_CONTACT, r.output
    reason = json.loads((out / "metrics.json").read_text())["status_reason"]
    assert "contact too late: detected at t = 2." in reason and "run's end at t = 2.998 s" in reason
    assert "traverse never began" in reason
    r = cli.invoke(app, ["run", "plane", "--duration", "2", "--out", str(tmp_path / "short")])
    assert r.exit_code == EXIT_NO_CONTACT and "peaked at 0.00 N" in r.output
    # CI's smoke run (.ci/run) reaches the traverse: it is ok (exit 0)
    assert "run plane --duration 5 " in (ROOT / ".ci" / "run").read_text()


class _DeclaresContactInTheAir:
    """Says `contact` from the first tick (a false trigger) and then descends at 5 mm/s until it presses:
    the path's dwell and traverse begin in free space, the tool touches only later."""

    def reset(self, ctx) -> None:
        self.dt, self.h = ctx.dt, None

    def step(self, obs):
        from cfpc_mj.api import Command

        self.h = obs.h_ref if self.h is None else self.h
        if obs.f_n < obs.f_d:
            self.h -= 0.005 * self.dt
        return Command.along_normal(obs, self.h, contact=True)


def test_a_traverse_begun_before_the_tool_touched_is_not_ok():
    from cfpc_mj.analysis.metrics import compute_metrics
    from cfpc_mj.loop import runner
    from cfpc_mj.scene.scenario import load_scenario

    scn = load_scenario("plane")
    scn = scn.model_copy(update={"timing": scn.timing.model_copy(update={"duration": 5.0})})
    res = runner.run(scn, _DeclaresContactInTheAir())
    m = compute_metrics(res.trace, res.status)
    t_trav = res.trace.meta["t_traverse_start"]
    assert t_trav < m.t_first_contact < 5.0  # it did touch, but after its pass had begun
    assert m.status == "no-contact" and "touched too late: the traverse began at" in m.status_reason


def test_bench_counts_a_no_contact_cell_failed_and_the_gate_fails_on_it(tmp_path):
    good, typo = _plane(tmp_path, "good", 20000.0), _plane(tmp_path, "typo", 20.0)
    base = bench.bench([Case(str(good), "constant", "cfpc", 0, 5.0)], tmp_path / "b-good", jobs=1)
    new = bench.bench([Case(str(typo), "constant", "cfpc", 0, 5.0)], tmp_path / "b-typo", jobs=1)
    (key,) = base["cells"]
    assert key == "my_cell/constant/cfpc" and base["cells"][key]["n_ok"] == 1
    cell = new["cells"][key]
    assert new["meta"]["n_failed"] == 1 and cell["n_ok"] == 0
    assert cell["failed"][0]["status"] == "no-contact" and "no contact" in cell["failed"][0]["reason"]
    assert cell["metrics"]["peak_force_n"]["values"] == [None]  # not measured
    assert "no-contact" in (tmp_path / "b-typo" / "summary.md").read_text()
    ok, _, msgs = compare(base, new, 0.1)
    assert not ok and any("1 failed case(s) (baseline 0)" in m and "no contact" in m for m in msgs)
    assert compare(base, base, 0.1)[0]


def test_a_rule_that_matches_no_cell_fails_and_every_rule_is_listed(tmp_path):
    rules = (ROOT / "benchmarks" / "gate.yaml").read_text().replace("controller: cfpc,", "controller: cfpc_typo,")
    (tmp_path / "typo.yaml").write_text(rules)
    base = str(ROOT / "benchmarks" / "baseline.json")
    r = cli.invoke(app, ["compare", base, base, "--rules", str(tmp_path / "typo.yaml")])
    assert r.exit_code == 1
    out = " ".join(r.output.split())
    assert "FAIL rule 'cfpc_typo overshoot_pct < 2 on plane, slope, curved, stepped, complex': matched no cells" in out
    assert "its controllers: cfpc, cfpc-robust, hfpc" in out
    assert out.count("matched no cells") == 4 and out.count("PASS rule") == 2 and out.endswith("FAIL")
    # the committed rules on the committed baseline: every rule listed, PASS
    r = cli.invoke(app, ["compare", base, base, "--rules", str(ROOT / "benchmarks" / "gate.yaml")])
    assert r.exit_code == 0, r.output
    assert " ".join(r.output.split()).count("PASS rule") == 6


def _cells(*ctrls: str) -> dict:
    def m(v: float) -> dict:
        return {"mean": v, "std": 0.0, "values": [v]}

    return {"version": 1, "meta": {}, "cells": {
        f"plane/constant/{c}": {"surface": "plane", "profile": "constant", "controller": c, "n": 1, "n_ok": 1,
                                "failed": [], "metrics": {k: m(0.1) for k in ("overshoot_n", "settling_time",
                                                                             "rmse")}} for c in ctrls}}


def test_no_worse_than_an_absent_controller_fails_unless_where_present(tmp_path):
    def gate(extra: str):
        path = tmp_path / "rules.yaml"
        path.write_text("rules:\n  - {controller: cfpc, metric: overshoot_n, no_worse_than: hfpc-naive"
                        + extra + "}\n")
        summary = _cells("cfpc", "hfpc")
        return compare(summary, summary, load_rules(path))

    ok, _, msgs = gate("")
    assert not ok and any("no 'hfpc-naive' cell to compare with beside plane/constant/cfpc" in m for m in msgs)
    ok, _, msgs = gate(", where_present: true")
    assert ok and any(m.startswith("PASS rule") and "0 cell(s) checked" in m for m in msgs)
    for bad, why in ((", where_present: yes please", "true or false"), (", where_present: 1", "true or false")):
        try:
            gate(bad)
        except GateError as exc:
            assert why in str(exc)
        else:
            raise AssertionError(f"{bad!r} accepted")
    path = tmp_path / "max.yaml"
    path.write_text("rules:\n  - {controller: cfpc, metric: overshoot_n, max: 1.0, where_present: true}\n")
    try:
        load_rules(path)
    except GateError as exc:
        assert "no_worse_than rule only" in str(exc)
    else:
        raise AssertionError("where_present on a max rule accepted")


def test_a_controller_that_raises_is_shown_with_file_line_and_traceback(tmp_path):
    ctrl = tmp_path / "broken.py"
    ctrl.write_text("class Broken:\n"
                    "    def reset(self, ctx):\n"
                    "        self.ctx = ctx\n"
                    "\n"
                    "    def step(self, obs):\n"
                    "        return rat  # noqa: F821\n")
    out = tmp_path / "run"
    r = cli.invoke(app, ["run", "plane", "--duration", "0.5", "--controller", f"{ctrl}:Broken", "--out", str(out)])
    assert r.exit_code == EXIT_UNSTABLE, r.output
    text = " ".join(r.output.split())
    assert "NameError: name 'rat' is not defined" in text
    assert f"(at {ctrl}, line 6, in step)" in text  # the one-line reason names file and line
    assert "Traceback (most recent call last)" in text and "return rat" in text
    meta = json.loads((out / "meta.json").read_text())
    assert f"{ctrl}, line 6, in step" in meta["reason"]
    assert 'line 6, in step' in meta["traceback"] and "NameError" in meta["traceback"]
