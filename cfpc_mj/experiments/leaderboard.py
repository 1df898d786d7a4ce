"""`cfpc-bench leaderboard`: every controller on the protocol's test split, ranked with intervals (issue 22).

The controllers: the built-ins with role `leaderboard` (controllers/presets.py), the example admittance
controller of a checkout, and any candidate a user names (`--controller SPEC`, optionally with the record
`cfpc-bench tune` wrote). Each runs every test scenario of every world (experiments/splits.py) with every
test seed through the one run path (case.run_case on the process pool; results in the one store, so an
interrupted leaderboard resumes). A controller whose tuning record saw a test scenario is refused: it is
listed with the reason and never ranked.

Per world and controller: the failure rate (the robustness maps' definition: unstable, an error, a peak over
1.5 x f_d, contact lost, overshoot over 2 %, or no contact) and the mean overshoot (% of f_d, true force),
peak (N), settling (s), RMSE (N) and contact losses over the runs that completed, each with a 95 % bootstrap
interval over the runs (scipy.stats.bootstrap, percentile, a fixed seed: the same numbers on a rerun). The
rank counts only differences the data support: every controller runs the same cells (scenario, seed), so
two are compared on their paired differences; a controller's rank is 1 + the number of controllers whose
mean paired difference has a 95 % bootstrap interval below 0, first in failures (0/1 per run), then, where
neither fails significantly less, in true-force overshoot (%): equal ranks where the data do not separate
them. `beaten_by` lists who.

Outputs in --out: results.jsonl (every run), leaderboard.json (the data behind everything), leaderboard.md
(the tables for the README), index.html with fig/ (viz/leaderboard_page.py) and, with recordings on, one
Rerun recording per cell and seed 0 under rrd/.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cfpc_mj.errors import CfpcError
from cfpc_mj.experiments.bench import execute, git_rev, json_float, metric_float, resumable
from cfpc_mj.experiments.case import Case, CaseResult, build_scenario, with_overrides
from cfpc_mj.experiments.splits import Split
from cfpc_mj.experiments.store import ResultStore
from cfpc_mj.outputs import atomic_write_json, atomic_write_text, file_slug

METRICS = ("overshoot_pct", "peak_force_n", "settling_time", "rmse", "contact_losses")
CI, N_BOOT, BOOT_SEED = 0.95, 2000, 0
FAILURE = ("a run fails when it goes unstable or errors, its true force peaks over 1.5 x f_d, it loses contact "
           "after first contact, its true-force overshoot exceeds 2 %, or it never does the task (no contact) "
           "- the robustness maps' definition")
RANK_RULE = ("rank = 1 + the number of controllers that beat it by a difference the data support: the 95 % "
             "bootstrap interval of the mean paired difference (the same scenarios and seeds) below 0, first in "
             "failures, then, where neither fails significantly less, in true-force overshoot; else a tie")
EXAMPLE = "examples/admittance.py:Admittance"


class LeaderboardError(CfpcError, ValueError):
    """The leaderboard cannot run as asked; the message is for the user."""


@dataclass(frozen=True)
class LeaderboardCase(Case):
    """One run of the test split: a bench Case plus its world, the test entry's name and overrides, and
    where to record it (a .rrd path, or None)."""

    world: str = ""
    entry: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()
    rrd: str | None = None

    @property
    def cell(self) -> str:
        return f"{self.world}/{self.entry}/{self.label}"

    @property
    def key(self) -> str:
        return f"{self.cell}#seed{self.seed}"

    def make_scenario(self):
        return with_overrides(build_scenario(self), self.overrides)

    def run_options(self, scn) -> dict[str, Any]:
        if self.rrd is None:
            return {}
        from cfpc_mj.viz.rerun_log import RerunRecorder

        Path(self.rrd).parent.mkdir(parents=True, exist_ok=True)
        meta = {"scenario": self.entry, "controller": self.controller, "seed": self.seed, "world": self.world}
        return {"observers": [RerunRecorder("save", self.rrd, meta, None, notify=lambda *_: None)]}

    def result(self, res, metrics, spec, scn, options: dict[str, Any]) -> CaseResult:
        from cfpc_mj.experiments.robustness import classify, f_desired_max

        m = asdict(metrics)
        failed, cause, _ = classify(res.status, m, f_desired_max(scn, self.profile))
        r = LeaderboardResult(self, metrics.status, res.reason or metrics.status_reason, m)
        r.failed, r.cause = failed or metrics.status != "ok", cause or ("" if metrics.status == "ok"
                                                                        else metrics.status)
        return r

    def failed(self, reason: str, wall_time: float, scn=None) -> CaseResult:
        return LeaderboardResult(self, "failed", reason, None, wall_time, failed=True, cause="error")


@dataclass
class LeaderboardResult(CaseResult):
    """A CaseResult with the failure verdict (failed, cause: the first failing criterion)."""

    failed: bool = False
    cause: str = ""


@dataclass
class Entrant:
    """A controller on the leaderboard. spec: its spec string; params: overrides (from a tuning record);
    record: its tuning record ({} when none); candidate: named by the user; refused: why it is not ranked."""

    spec: str
    params: dict[str, Any] = field(default_factory=dict)
    record: dict[str, Any] = field(default_factory=dict)
    candidate: bool = False
    refused: str = ""

    @property
    def label(self) -> str:
        return Case("", "", self.spec, 0).label


def default_entrants() -> list[Entrant]:
    """The built-ins with role `leaderboard`, each with its preset's tuning record, and the example controller
    of a checkout."""
    from cfpc_mj.controllers.presets import presets
    from cfpc_mj.resources import repo_root

    out = [Entrant(name, record={"scenarios": list(p.tuned_on), "how": p.tuning})
           for name, p in presets().items() if "leaderboard" in p.roles]
    example = repo_root() / EXAMPLE.split(":")[0]
    if example.is_file():
        out.append(Entrant(f"{example}:{EXAMPLE.split(':')[1]}",
                           record={"scenarios": ["plane"], "how": "the example's own defaults, set by hand on plane"}))
    return out


def check_entrants(entrants: Sequence[Entrant], split: Split) -> None:
    """Refuse (set .refused) every entrant whose tuning record saw a test scenario; ControllerError for a
    spec that cannot be built."""
    from cfpc_mj.controllers.registry import resolve

    test = split.test_names()
    for e in entrants:
        resolve(e.spec, e.params).build()
        seen = set(e.record.get("scenarios") or [])
        bad = sorted(seen & test)
        if bad:
            e.refused = f"tuned on the test split: its tuning saw {', '.join(bad)}"


def tune_candidates(entrants: Sequence[Entrant], split: Split, budget: int, out: Path, jobs: int = 2) -> None:
    """Tune each entrant by the one procedure (tuning.tune, into out/tune-<label>) and give it the best
    parameters and the record."""
    from cfpc_mj.experiments.tuning import tune

    for e in entrants:
        rec = tune(e.spec, split, budget, Path(out) / f"tune-{file_slug(e.label)}", jobs=jobs, params=e.params)
        e.params, e.record = {**e.params, **rec["best"]["params"]}, rec


def plan(entrants: Sequence[Entrant], split: Split, rrd_dir: Path | None = None) -> list[LeaderboardCase]:
    """Every run of the test split for the entrants that are not refused (seed 0 recorded when rrd_dir)."""
    cases: list[LeaderboardCase] = []
    for e in entrants:
        if e.refused:
            continue
        for world, entries in split.worlds.items():
            for t in entries:
                for sd in split.test_seeds:
                    rrd = (str(rrd_dir / world / t.name / file_slug(e.label) / f"seed{sd}.rrd")
                           if rrd_dir is not None and sd == split.test_seeds[0] else None)
                    cases.append(LeaderboardCase(t.scenario, split.test_profile, e.spec, sd,
                                                 params=tuple(sorted(e.params.items())), world=world,
                                                 entry=t.name, overrides=t.overrides, rrd=rrd))
    return cases


# -- statistics -------------------------------------------------------------------------------------
def interval(values: Sequence[float]) -> dict[str, float | None]:
    """Mean and 95 % percentile-bootstrap interval of the finite values (None when there are none)."""
    from scipy.stats import bootstrap

    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "lo": None, "hi": None}
    mean = float(np.mean(v))
    if v.size == 1 or np.all(v == v[0]):
        return {"mean": mean, "lo": mean, "hi": mean}
    ci = bootstrap((v,), np.mean, n_resamples=N_BOOT, confidence_level=CI, method="percentile",
                   rng=np.random.default_rng(BOOT_SEED)).confidence_interval
    return {"mean": mean, "lo": float(ci.low), "hi": float(ci.high)}


def paired_better(a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether a is lower than b by a difference the data support: the 95 % percentile-bootstrap interval
    of the mean of the paired differences a - b (over the cells where both are defined: the same scenario
    and seed) lies entirely below 0. A fixed seed: the same verdict on a rerun."""
    from scipy.stats import bootstrap

    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = (x - y)[np.isfinite(x) & np.isfinite(y)]
    if d.size == 0 or not np.any(d):
        return False
    if d.size == 1 or np.all(d == d[0]):
        return bool(d[0] < 0)
    ci = bootstrap((d,), np.mean, n_resamples=N_BOOT, confidence_level=CI, method="percentile",
                   rng=np.random.default_rng(BOOT_SEED)).confidence_interval
    return bool(ci.high < 0)


def rank(rows: list[dict[str, Any]], samples: dict[str, dict[str, np.ndarray]]) -> None:
    """Set each row's rank and beaten_by (see the module doc). samples: per controller, per criterion
    ('failed': 0/1, 'overshoot_pct': NaN where the run did not complete), aligned by cell."""
    for r in rows:
        me = samples[r["controller"]]
        beaten_by = []
        for o in rows:
            if o is r:
                continue
            other = samples[o["controller"]]
            if paired_better(other["failed"], me["failed"]):
                beaten_by.append(o["controller"])
            elif not paired_better(me["failed"], other["failed"]) and \
                    paired_better(other["overshoot_pct"], me["overshoot_pct"]):
                beaten_by.append(o["controller"])
        r["rank"], r["beaten_by"] = 1 + len(beaten_by), beaten_by


def world_table(results: Sequence[LeaderboardResult], entrants: Sequence[Entrant], world: str) -> dict[str, Any]:
    """One world's rows (ranked, sorted by rank then failure rate then overshoot) and cells."""
    rows, cells, samples = [], [], {}
    for e in entrants:
        if e.refused:
            continue
        mine = sorted((r for r in results if r.case.world == world and r.case.controller == e.spec),
                      key=lambda r: (r.case.entry, r.case.seed))
        done = [r for r in mine if r.metrics is not None and r.status in ("ok", "degraded")]
        done_ids = {id(r) for r in done}
        row = {"controller": e.label, "n_runs": len(mine), "n_failed": sum(r.failed for r in mine),
               "failure_rate": interval([float(r.failed) for r in mine])}
        for k in METRICS:
            row[k] = interval([metric_float(r.metrics.get(k)) for r in done])
        rows.append(row)
        samples[e.label] = {  # by cell (scenario, seed), the same order for every controller
            "failed": np.array([float(r.failed) for r in mine]),
            "overshoot_pct": np.array([metric_float(r.metrics.get("overshoot_pct")) if id(r) in done_ids else math.nan
                                       for r in mine])}
        for r in mine:
            m = r.metrics or {}
            cells.append({"controller": e.label, "scenario": r.case.entry, "seed": r.case.seed, "status": r.status,
                          "failed": bool(r.failed), "cause": r.cause, "reason": r.reason,
                          **{k: json_float(metric_float(m.get(k))) for k in METRICS}, "rrd": r.case.rrd})
    sizes = {len(v["failed"]) for v in samples.values()}
    if len(sizes) > 1:
        raise LeaderboardError(f"world {world}: controllers ran different numbers of cells ({sorted(sizes)}); "
                               "rerun with --resume to complete them")
    rank(rows, samples)
    rows.sort(key=lambda r: (r["rank"], _key(r["failure_rate"]), _key(r["overshoot_pct"]), r["controller"]))
    return {"rows": rows, "cells": cells}


def _key(iv: dict) -> float:
    return math.inf if iv["mean"] is None else iv["mean"]


def _controller_info(e: Entrant) -> dict[str, Any]:
    from cfpc_mj.controllers.registry import resolve

    spec = resolve(e.spec, e.params)
    params = spec.params()
    doc = (getattr(spec.factory, "__doc__", None) or "").strip()
    return {"label": e.label, "spec": e.spec, "description": spec.description, "source": spec.source,
            "params": {k: v for k, v in (asdict(params).items() if params is not None else [])
                       if isinstance(v, (int, float, str, bool, type(None)))},
            "law": doc, "reference": doc.splitlines()[0] if doc else "", "candidate": e.candidate,
            "tuning": e.record or None, "refused": e.refused or None}


def summarize(results: Sequence[LeaderboardResult], entrants: Sequence[Entrant], split: Split,
              meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """leaderboard.json's content."""
    return {"version": 1, **(meta or {}),
            "protocol": {**split.to_json(), "ci": CI, "bootstrap": N_BOOT, "failure": FAILURE, "rank_rule": RANK_RULE},
            "controllers": {e.label: _controller_info(e) for e in entrants},
            "refused": {e.label: e.refused for e in entrants if e.refused},
            "worlds": {w: world_table(results, entrants, w) for w in split.worlds}}


def markdown(data: dict[str, Any]) -> str:
    """leaderboard.md: a table per world (rank, controller, failure rate, overshoot, settling, RMSE)."""
    def iv(x: dict, fmt: str, scale: float = 1.0) -> str:
        if x["mean"] is None:
            return "n/a"
        return f"{x['mean'] * scale:{fmt}} [{x['lo'] * scale:{fmt}}, {x['hi'] * scale:{fmt}}]"

    out = []
    for w, t in data["worlds"].items():
        out += [f"**{w}** ({', '.join(data['protocol']['test_split']['scenarios'][w])}; seeds "
                f"{', '.join(map(str, data['protocol']['test_split']['seeds']))})", "",
                "| rank | controller | failure rate (%) | overshoot (%) | settling (s) | RMSE (N) |",
                "|---:|---|---|---|---|---|"]
        for r in t["rows"]:
            out.append(f"| {r['rank']} | {r['controller']} | {iv(r['failure_rate'], '.0f', 100.0)} | "
                       f"{iv(r['overshoot_pct'], '.1f')} | {iv(r['settling_time'], '.2f')} | {iv(r['rmse'], '.2f')} |")
        out.append("")
    if data.get("refused"):
        out += ["Not ranked: " + "; ".join(f"{k} ({v})" for k, v in data["refused"].items()) + ".", ""]
    return "\n".join(out)


def run_leaderboard(entrants: Sequence[Entrant], split: Split, out: Path, jobs: int = 2, resume: bool = False,
                    recordings: bool = False, on_result: Callable[[CaseResult], None] | None = None,
                    on_start: Callable[[int, int], None] | None = None, page: bool = True) -> dict[str, Any]:
    """Run (or resume) the test split into out/ and write leaderboard.json, leaderboard.md and the page."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_entrants(entrants, split)
    cases = plan(entrants, split, out / "rrd" if recordings else None)
    store = ResultStore(out)
    kept: list[LeaderboardResult] = []
    if resume:
        recs, _ = resumable(store, cases)  # ResumeError when a record of these cases has other settings
        store.open(resume=True, keep=recs)
        by_key = {c.key: c for c in cases}
        for rec in recs:  # back to the leaderboard's own case and verdict
            c = by_key.get(rec["key"])
            if c is not None:
                kept.append(LeaderboardResult(c, rec["status"], rec.get("reason", ""), rec.get("metrics"),
                                              rec.get("wall_time", 0.0), rec.get("worker", 0),
                                              failed=bool(rec.get("failed", True)), cause=str(rec.get("cause", ""))))
    else:
        store.open(resume=False)
    done = {r.case.key for r in kept}
    todo = [c for c in cases if c.key not in done]
    if on_start:
        on_start(len(todo), len(kept))
    t0 = time.perf_counter()
    new = execute(todo, jobs=jobs, store=store, on_result=on_result)
    results = [*kept, *new]
    meta = {"created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "n_runs": len(cases), "n_resumed": len(kept),
            "wall_time_s": round(time.perf_counter() - t0, 1), "jobs": jobs}
    meta["git"] = git_rev()
    data = summarize(results, entrants, split, meta)
    for t in data["worlds"].values():  # recordings relative to the folder: the page links them from there
        for c in t["cells"]:
            if c["rrd"] is not None:
                c["rrd"] = Path(c["rrd"]).relative_to(out).as_posix() if Path(c["rrd"]).is_relative_to(out) \
                    else c["rrd"]
    atomic_write_json(out / "leaderboard.json", data, indent=1)
    atomic_write_text(out / "leaderboard.md", markdown(data))
    if page:
        from cfpc_mj.viz.leaderboard_page import write_page

        write_page(data, out)
    return data


__all__ = ["Entrant", "LeaderboardCase", "LeaderboardError", "LeaderboardResult", "check_entrants",
           "default_entrants", "interval", "markdown", "plan", "rank", "run_leaderboard", "summarize",
           "tune_candidates", "world_table"]
