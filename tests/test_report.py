"""The quick report end to end, with the example controller as a candidate (34 short simulated runs
on 2 workers; ~30-90 s wall), and the report's runs against bench's."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cfpc_mj.api import ControllerError
from cfpc_mj.cli.report import report_main
from cfpc_mj.experiments.bench import DEFAULT_CONTROLLERS, Case, run_case
from cfpc_mj.experiments.report import (
    Plan,
    ReportCase,
    candidate_surfaces,
    make_report,
    plan_cases,
)

EXAMPLE = str(Path(__file__).resolve().parents[1] / "examples" / "admittance.py") + ":Admittance"


def test_plans_have_unique_keys_and_quick_is_small() -> None:
    for plan in (Plan(), Plan.quick()):
        for cands in ((), (EXAMPLE,)):
            keys = [j.key for j in plan_cases(plan, cands)]
            assert len(keys) == len(set(keys))
    assert len(plan_cases(Plan.quick())) < 40 < len(plan_cases(Plan()))  # quick: 35 (section 9 adds 7)


def test_candidates_add_runs_only_when_given_and_reuse_the_tracking_runs() -> None:
    plan = Plan.quick()
    from cfpc_mj.experiments.report import FORCE_MODE_SECTION

    plain = plan_cases(plan)
    # without a candidate: only section 9's runs (CFPC against UR's force_mode, traces saved)
    vs = {(c.surface, c.controller) for c in plain if c.name.startswith("vs/")}
    assert all(c.save for c in plain if c.name.startswith("vs/"))
    assert vs == {(s, c) for s in candidate_surfaces(plan) for c in FORCE_MODE_SECTION} - {
        (c.surface, c.controller) for c in plain if c.name.startswith("track/") and c.profile == "constant"}
    with_c = plan_cases(plan, (EXAMPLE,))
    assert with_c[:len(plain)] == plain
    extra = with_c[len(plain):]
    assert candidate_surfaces(plan) == ("plane", "plane-ur5e")
    assert candidate_surfaces(Plan()) == tuple(x for s in Plan().surfaces for x in (s, f"{s}-ur5e"))
    # every (surface, controller) pair is run exactly once; the paper-world baselines already in the
    # tracking section (same scenario, seed, duration, parameters) are not run again
    pairs = {(c.surface, c.controller) for c in extra}
    want = {(s, c) for s in candidate_surfaces(plan) for c in (*DEFAULT_CONTROLLERS, EXAMPLE)} - vs
    tracked = {(c.surface, c.controller) for c in plain if c.name.startswith("track/") and c.profile == "constant"}
    assert pairs == want - tracked and len(extra) == len(pairs)
    assert ("plane", "cfpc") in tracked and ("plane", "cfpc") not in pairs


def test_a_report_case_gives_bench_s_metrics() -> None:
    """The report's cases and bench's run through the one run_case: the same case gives the same numbers
    (ReportCase's hooks add trace features on top)."""
    base = Case("plane", "constant", EXAMPLE, 0, 4.5)  # 4.5 s: to the traverse (ok)
    r_bench = run_case(base)
    r_report = run_case(ReportCase(*(getattr(base, f) for f in ("surface", "profile", "controller", "seed",
                                                                      "duration")), name="x"))
    assert r_bench.status == r_report.status == "ok"
    assert r_bench.metrics is not None and r_report.metrics is not None
    for k, v in r_bench.metrics.items():
        w = r_report.metrics[k]
        assert (v == w) or (isinstance(v, float) and math.isnan(v) and math.isnan(w)), k
    assert math.isnan(r_report.feat["s_jump"])  # the example has no selection-weight channel
    assert r_report.feat["t_touch"] > 0 and r_report.ctrl_params == {"m": 0.0, "b": 1500.0, "v_max": 0.02}


def test_a_bad_candidate_is_refused_before_anything_runs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(ControllerError):
        make_report(tmp_path / "a", quick=True, candidates=["no/such/file.py:Nope"])
    assert not (tmp_path / "a").exists()
    assert report_main(tmp_path / "b", quick=True, candidates=[EXAMPLE.replace(":Admittance", ":NoSuchClass")]) == 2
    err = capsys.readouterr().err
    assert "NoSuchClass" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "b").exists()


#: every test below shares the quick report (~30 s to make): slow
slow_report = pytest.mark.slow


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_report(tmp_path_factory.mktemp("report"), jobs=2, quick=True, candidates=[EXAMPLE])


@slow_report
def test_quick_report_has_every_section_and_the_claim_table(quick_report: Path) -> None:
    text = quick_report.read_text()
    for head in ("## 1. Simulations", "## 2. Constant and variable force tracking", "## 3. Grinding at 10 N",
                 "## 4. Stability map", "## 5. Ablation", "## 6. Sensitivity", "## 7. The paper's claims"):
        assert head in text
    assert "| paper's claim | our number | verdict |" in text
    claims = text.split("## 7. The paper's claims")[1].split("## 1.")[0]
    assert claims.count("\n| ") >= 8  # header + at least 7 claims
    assert "0.059" in text and "0.031" in text  # the paper's Ra beside ours
    assert "HFPC-naive (baseline" in text  # the naive baseline is labelled as such
    assert "Runs that failed to run" not in text


@slow_report
def test_quick_report_writes_the_figures(quick_report: Path) -> None:
    out = quick_report.parent
    for rel in ("fig/grinding.png", "fig/stability.png", "fig/sensitivity.png", "fig/plane/force_cfpc.png",
                "fig/plane/force_hfpc.png", "fig/plane/position.png", "fig/plane/weights.png"):
        p = out / rel
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", rel
        assert f"]({rel})" in quick_report.read_text()


@slow_report
def test_quick_report_sets_cfpc_against_ur_force_mode(quick_report: Path) -> None:
    """Section 9: the proposed and the real-world CFPC against UR's force_mode presets on both worlds, a
    row per surface and controller, and the force figure from their saved traces."""
    from cfpc_mj.controllers.presets import with_role
    from cfpc_mj.experiments.report import FORCE_MODE_SECTION

    text = quick_report.read_text()
    sec = text.split("## 9. CFPC against UR's force_mode")[1].split("\n## ")[0]
    assert set(with_role("force-mode")) <= set(FORCE_MODE_SECTION) and "cfpc" in FORCE_MODE_SECTION
    rows = [ln for ln in sec.splitlines() if ln.startswith("| plane")]
    assert [r.split(" | ")[1] for r in rows] == list(FORCE_MODE_SECTION) * 2  # plane, then plane-ur5e
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        assert cells[-1].split(" (")[0] in ("ok", "degraded", "unstable", "no-contact", "protective-stop"), r
        assert not cells[-1].endswith("at )"), r  # a reason is cut at a clause, never before its number
        if cells[-1] == "ok":
            assert all(float(c) >= 0 for c in cells[2:8]), r
    assert "](fig/force-mode.png)" in sec
    png = quick_report.parent / "fig" / "force-mode.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for c in FORCE_MODE_SECTION:  # every curve of the figure is a saved trace
        assert (quick_report.parent / "runs" / f"vs/plane-ur5e/{c}" / "trace.npz").is_file(), c


@slow_report
def test_quick_report_has_the_candidate_section(quick_report: Path) -> None:
    text = quick_report.read_text()
    assert text.count("Candidate against the baselines") == 1
    sec = text.split("## 10. Candidate against the baselines")[1]
    rows = [ln for ln in sec.splitlines() if ln.startswith("| plane")]
    # 2 surfaces (both worlds) x (candidate + 3 baselines), each a row with a number in every column
    assert len(rows) == 2 * (1 + len(DEFAULT_CONTROLLERS))
    for surf in ("plane", "plane-ur5e"):
        ctrls = [r.split(" | ")[1] for r in rows if r.startswith(f"| {surf} |")]
        assert ctrls == [f"**{EXAMPLE}** (candidate)", *DEFAULT_CONTROLLERS]
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        if cells[8] != "ok":  # a baseline that did not run ok (UR's force mode as shipped hits at 0.1 m/s):
            assert all(c == "n/a" or float(c) >= 0 for c in cells[2:8]), r  # no numbers it does not have
            assert "candidate" not in cells[1] and cells[1] not in ("hfpc", "cfpc", "cfpc-robust"), r
            continue
        assert all(float(c) >= 0 for c in cells[2:8]), r  # overshoot, peak, settling, RMSE x2, losses
    # the paper-world baselines are the tracking section's runs: the same numbers in both tables
    track = text.split("### constant profile")[1].split("### variable profile")[0]
    cfpc_track = next(ln for ln in track.splitlines() if ln.startswith("| plane | CFPC |")).split(" | ")
    cfpc_vs = next(r for r in rows if r.startswith("| plane | cfpc |")).split(" | ")
    # overshoot %, peak N, settling s
    assert (cfpc_vs[2], cfpc_vs[3], cfpc_vs[4]) == (cfpc_track[2], cfpc_track[4], cfpc_track[5])
    pngs = list((quick_report.parent / "fig").glob("candidate-*.png"))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"](fig/{pngs[0].name})" in sec
    claims = text.split("## 7. The paper's claims")[1].split("## 1.")[0]
    assert "Admittance" not in claims  # the claims table stays about the presets


def test_cli_report_takes_repeatable_controllers(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cfpc_mj.cli.main import app

    r = CliRunner().invoke(app, ["report", "--quick", "--out", str(tmp_path / "r"), "--controller", EXAMPLE,
                                 "--controller", str(tmp_path / "missing.py") + ":X"])
    assert r.exit_code == 2, r.output  # the second spec is bad: refused before any run
    assert "missing.py" in r.output and not (tmp_path / "r").exists()


def test_candidate_section_counts_only_runs_that_completed(tmp_path: Path) -> None:
    """The section from made-up results (no simulation): the table has every pair, and the 'at least as
    good as the best baseline' count ignores baselines that went unstable and never credits a
    candidate run that did; a degraded run's metrics stand (as in bench's summary)."""
    from cfpc_mj.experiments.bench import CaseResult
    from cfpc_mj.experiments.report import VS_COLS, _sec_candidate, _vs_case

    plan = Plan.quick()
    res = {}
    for surf, cand_status in (("plane", "ok"), ("plane-ur5e", "unstable")):
        for i, c in enumerate((EXAMPLE, *DEFAULT_CONTROLLERS)):
            # the candidate is best on every metric; the first baseline is better still but unstable
            v = 0.5 if c == EXAMPLE else (0.1 if i == 1 else 1.0 + i)
            status = cand_status if c == EXAMPLE else ("unstable" if i == 1 else "degraded" if i == 2 else "ok")
            case = _vs_case(plan, surf, c)
            res[case.key] = CaseResult(case, status, "", {k: v for k, _, _ in VS_COLS})
    text = _sec_candidate(res, plan, tmp_path, EXAMPLE, 9)
    assert text.startswith(f"## 9. Candidate against the baselines: `{EXAMPLE}`")
    assert text.count(f"| **{EXAMPLE}** (candidate) |") == 2
    for _, head, _ in VS_COLS:
        assert f"| {head} | 1 / 2 |" in text  # plane counts; plane-ur5e's candidate run was unstable
    # a degraded baseline's numbers stand: one better than the candidate's takes plane's count away
    deg = _vs_case(plan, "plane", DEFAULT_CONTROLLERS[1])
    res[deg.key] = CaseResult(deg, "degraded", "", {k: 0.2 for k, _, _ in VS_COLS})
    text = _sec_candidate(res, plan, tmp_path, EXAMPLE, 9)
    for _, head, _ in VS_COLS:
        assert f"| {head} | 0 / 2 |" in text
    assert len(list((tmp_path / "fig").glob("candidate-*.png"))) == 1


@slow_report
def test_an_interrupted_report_resumes_with_only_the_runs_left(tmp_path: Path) -> None:
    """Ctrl-C after 5 finished runs keeps them (results.pkl, interrupted.json); --resume runs only the
    others and writes the report; a later report without --resume sets the cache aside, never deletes it."""
    import pickle

    out = tmp_path / "r"
    n_cases = len(plan_cases(Plan.quick(), runs_dir=out / "runs"))
    seen: list[str] = []

    def stop_after_five(i: int, n: int, r) -> None:
        seen.append(r.case.key)
        if len(seen) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        make_report(out, jobs=2, quick=True, progress=stop_after_five)
    assert not (out / "report.md").exists()
    first = set(seen)
    with (out / "results.pkl").open("rb") as f:
        cached = []
        while True:
            try:
                cached.append(pickle.load(f).case.key)
            except EOFError:
                break
    assert first <= set(cached) and len(cached) >= 5
    again: list[str] = []
    report = make_report(out, jobs=2, quick=True, resume=True, progress=lambda i, n, r: again.append(r.case.key))
    assert not set(again) & set(cached) and len(again) + len(cached) == n_cases
    text = report.read_text()
    assert f"{len(cached)} of them kept from the previous run" in text
    assert "## Runs that failed to run" not in text and not (out / "interrupted.json").exists()
    make_report(out, jobs=2, quick=True)  # afresh: the full cache of the resumed report is set aside
    assert len(list(out.glob("results.*.pkl"))) == 1
