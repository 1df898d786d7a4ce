"""The benchmark matrix (surfaces x profiles x controllers x seeds), its summary, and the CI gate.

One *case* is one closed-loop run of a built-in scenario (or a YAML path) with one controller preset,
one force profile and one sensor-noise seed. Each case builds everything (scenario, backend,
kinematics, estimator, controller) from its inputs inside the worker, so the same case gives the same
metrics alone, in the local process pool, or on Ray.

Cases run on the shared process pool (pool.py: spawned workers) with `jobs` workers, or on a
Ray cluster (`ray=ADDRESS`, optional extra). Every finished case is appended at once to
`results.jsonl`, so nothing computed is lost if the matrix is interrupted; a case that raises, goes
unstable or fails is recorded with status and reason and the rest of the matrix completes.

Ctrl-C or SIGTERM stops a matrix within about a second with every finished case kept and the summary
marked interrupted; `resume=True` (`--resume`) runs only the cases not yet in `results.jsonl`; a
rerun without it renames the old `results.jsonl` to `results.<time>.jsonl` instead of deleting it.

Outputs in `out/`: `results.jsonl` (one record per case), `summary.json` (per cell =
surface/profile/controller[/param=value]: mean, std and per-seed values of every metric),
`summary.md` (controllers side by side) and `comparison.png`.

Units follow metrics.py: forces N, times s, overshoot_pct %, tangential_rmse m.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from cfpc_mj.analysis.gate import GATED_METRICS, Tolerance, compare
from cfpc_mj.controllers.presets import with_role
from cfpc_mj.errors import CfpcError
from cfpc_mj.experiments.case import SCENARIO_PARAMS, Case, CaseResult, build_controller, build_scenario, run_case
from cfpc_mj.experiments.pool import run_pool
from cfpc_mj.experiments.store import ResultStore, read_records
from cfpc_mj.outputs import atomic_savefig, atomic_write_json, atomic_write_text

__all__ = ["Case", "CaseResult", "GATED_METRICS", "SCENARIO_PARAMS", "Tolerance", "bench", "build_controller",
           "build_scenario", "compare", "execute", "fmt_cell", "json_float", "matrix", "metric_float", "run_case",
           "sweep"]

SUMMARY_VERSION = 1
#: The paper's (idealised) world and the same surfaces in a real UR5e's world (servoJ latency, built-in sensor),
#: the paper's complex free-form surface in both, and the two parts from files (a heightfield casting and
#: a mesh blade, docs/surfaces.md).
DEFAULT_SURFACES = ("plane", "slope", "curved", "stepped", "complex", "plane-ur5e", "slope-ur5e", "curved-ur5e",
                    "stepped-ur5e", "complex-ur5e", "casting", "blade")
DEFAULT_PROFILES = ("constant", "variable")
#: The default matrix's controllers: the presets with role `bench` (controllers/presets.py).
DEFAULT_CONTROLLERS = with_role("bench")
DEFAULT_SEEDS = 3
#: Statuses whose metrics stand in a summary (a degraded run still counts as a failed seed).
MEASURED = ("ok", "degraded")
#: Metrics shown in summary.md / the compare table.
SHOWN_METRICS = ("overshoot_n", "overshoot_pct", "settling_time", "rmse", "steady_state_error",
                 "tangential_rmse")
SWEEP_PARAMS = SCENARIO_PARAMS + ("<any controller parameter, e.g. lam, f_lim, beta>",)


# -- cases (cfpc_mj.experiments.case) -------------------------------------------------------------
def matrix(surfaces: Sequence[str] = DEFAULT_SURFACES, profiles: Sequence[str] = DEFAULT_PROFILES,
           controllers: Sequence[str] = DEFAULT_CONTROLLERS, seeds: int | Sequence[int] = DEFAULT_SEEDS,
           duration: float | None = None, param: str | None = None,
           values: Sequence[float] = (), params: dict[str, Any] | None = None,
           controller_config: str | None = None) -> list[Case]:
    """All cases of the matrix. seeds: a count (0..N-1) or explicit seeds; controller_config: a YAML of
    parameters for every controller. params: controller parameter overrides, `key` for every controller,
    `NAME.key` for the controller named NAME only (its label in the cells: a registered name, or the
    part after ':' of module:Name / file.py:Name). ValueError for a NAME that is not in the matrix."""
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    vals: list[float | None] = list(values) if param else [None]
    per = controller_params(controllers, params or {})
    return [Case(s, p, c, sd, duration, param, v, per[c], controller_config)
            for s in surfaces for p in profiles for c in controllers for v in vals for sd in seed_list]


def controller_params(controllers: Sequence[str], params: dict[str, Any]) -> dict[str, tuple[tuple[str, Any], ...]]:
    """Each controller's overrides from `key` (all) and `NAME.key` (the one labelled NAME) entries."""
    labels = {c: Case("", "", c, 0).label for c in controllers}
    shared = {k: v for k, v in params.items() if "." not in k}
    own: dict[str, dict[str, Any]] = {c: dict(shared) for c in controllers}
    for key, value in params.items():
        if "." not in key:
            continue
        name, _, field_name = key.rpartition(".")
        targets = [c for c, label in labels.items() if label == name]
        if not targets:
            raise ValueError(f"--param {key}: no controller named {name!r} in this comparison; its controllers: "
                             f"{', '.join(labels.values())}")
        for c in targets:
            own[c][field_name] = value
    return {c: tuple(own[c].items()) for c in controllers}


def check_cases(cases: Sequence[Case]) -> None:
    """Resolve every case's scenario and controller before any runs (ScenarioError / ControllerError
    / ValueError for the user), so a typo fails at once instead of in every case."""
    seen: set[tuple] = set()
    for c in cases:
        key = (c.surface, c.controller, c.params, c.controller_config, c.param, c.value, c.duration)
        if key in seen:
            continue
        seen.add(key)
        scn = build_scenario(c)
        if c.profile not in scn.profiles:
            raise ValueError(f"scenario {c.surface!r} has no profile {c.profile!r}; it has: "
                             f"{', '.join(scn.profiles)}")
        build_controller(c).build()


# -- execution ---------------------------------------------------------------------------------------
def execute(cases: Sequence[Case], jobs: int = 2, store: ResultStore | None = None,
            ray: str | None = None,
            on_result: Callable[[CaseResult], None] | None = None) -> list[CaseResult]:
    """Run cases, each through case.run_case (the one run path; a Case subclass adds its command's
    extras by its hooks); append each finished one to `store` (store.py, opened by the caller) at once.
    jobs <= 1 runs in this process (no pool); ray: a Ray address ('auto', 'ray://host:10001', 'local')
    to run there instead. A worker that died gives the case's own failed result (`Case.failed`)."""
    done: list[CaseResult] = []

    def record(r: CaseResult) -> None:
        if store is not None:
            store.append(r)
        done.append(r)
        if on_result:
            on_result(r)

    if ray:
        _execute_ray(cases, ray, record)
    else:
        run_pool(run_case, cases, jobs, record, preload=("cfpc_mj.analysis.metrics", "cfpc_mj.loop.runner"),
                 on_crash=lambda c, exc: c.failed(f"{type(exc).__name__}: {exc}", 0.0))
    order = {c.key: i for i, c in enumerate(cases)}
    return sorted(done, key=lambda r: order.get(r.case.key, 0))


class RayUnavailable(CfpcError, RuntimeError):
    """--ray was given but the optional `ray` extra is not installed."""


def require_ray(address: str | None) -> None:
    """Raise RayUnavailable early when a Ray address is given but ray is not importable."""
    if address:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise RayUnavailable("--ray needs the optional Ray extra: pip install 'cfpc-bench[ray]' "
                                 "(ray is not importable in this environment)") from None


def _execute_ray(cases: Sequence[Case], address: str, record: Callable[[CaseResult], None]) -> None:
    """The cases as Ray tasks (ray_exec.execute_ray: the package and the user's files shipped in the
    runtime environment, a task lost with its node retried elsewhere)."""
    require_ray(address)
    from cfpc_mj.experiments.ray_exec import execute_ray

    execute_ray(cases, address, record, run_case,
                on_crash=lambda c, exc: c.failed(f"ray task failed: {type(exc).__name__}: {exc}", 0.0))


# -- summary -----------------------------------------------------------------------------------------
def _metric_names() -> list[str]:
    from cfpc_mj.analysis.metrics import Metrics

    return [f.name for f in fields(Metrics) if f.name not in ("status", "force_source")]


def metric_float(x: Any) -> float:
    """A metric's value as a float (NaN when it is missing or not a number, e.g. never settled)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _stats(vals: list[float]) -> tuple[float, float]:
    fin = [v for v in vals if math.isfinite(v)]
    if not fin:
        return math.nan, math.nan
    mean = sum(fin) / len(fin)
    std = math.sqrt(sum((v - mean) ** 2 for v in fin) / len(fin))
    return mean, std


def summarize(results: Iterable[CaseResult], meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """summary.json content. Per cell: surface, profile, controller, param, value, seeds, n, n_ok,
    failed [{seed, status, reason}] (every seed not ok: unstable, failed, no-contact, degraded),
    metrics {name: {mean, std, values}} where values are per seed (null for a failed, unstable or
    no-contact seed: not measured; kept for a degraded one;
    mean and std (population) over the finite ones). A cell whose value is NaN/None in every seed
    (e.g. never settled) has mean null."""
    names = _metric_names()
    cells: dict[str, dict[str, Any]] = {}
    for r in sorted(results, key=lambda r: (r.case.cell, r.case.seed)):  # per-seed order, any run order
        c = r.case
        cell = cells.setdefault(c.cell, {"surface": c.cell.split("/")[0], "profile": c.profile,
                                         "controller": c.label, "param": c.param, "value": c.value,
                                         "seeds": [], "n": 0, "n_ok": 0, "failed": [], "wall_time": [],
                                         "_vals": {n: [] for n in names}})
        cell["seeds"].append(c.seed)
        cell["n"] += 1
        cell["wall_time"].append(round(r.wall_time, 3))
        ok = r.status == "ok" and r.metrics is not None
        # a degraded run completed: its metrics stand, but it counts as a failed seed; a no-contact
        # run never did the task (never touched, or never reached the traverse): not measured
        measured = r.status in MEASURED and r.metrics is not None
        if ok:
            cell["n_ok"] += 1
        else:
            cell["failed"].append({"seed": c.seed, "status": r.status, "reason": r.reason})
        for n in names:
            cell["_vals"][n].append(metric_float(r.metrics.get(n)) if measured else math.nan)
    for cell in cells.values():
        vals = cell.pop("_vals")
        cell["metrics"] = {}
        for n, v in vals.items():
            mean, std = _stats(v)
            cell["metrics"][n] = {"mean": json_float(mean), "std": json_float(std),
                                  "values": [json_float(x) for x in v]}
    return {"version": SUMMARY_VERSION, "meta": meta or {}, "cells": dict(sorted(cells.items()))}


def json_float(x: float | None) -> float | None:
    """JSON-safe float: NaN / inf / None -> null."""
    return None if x is None or not math.isfinite(x) else float(x)


def fmt_cell(m: dict[str, Any] | None, digits: int = 2) -> str:
    if not m or m.get("mean") is None:
        return "n/a"
    return f"{m['mean']:.{digits}f} ± {m['std']:.{digits}f}"


def summary_markdown(summary: dict[str, Any]) -> str:
    """Table: one row per surface/profile[/param], controllers side by side for each shown metric."""
    cells = summary["cells"]
    ctrls = list(dict.fromkeys(c["controller"] for c in cells.values()))  # in the matrix's order
    groups: dict[str, dict[str, dict]] = {}
    for cell in cells.values():
        g = f"{cell['surface']}/{cell['profile']}"
        if cell.get("param"):
            g += f"/{cell['param']}={cell['value']:g}"
        groups.setdefault(g, {})[cell["controller"]] = cell
    lines = ["# Benchmark summary", "",
             "Mean ± std over seeds. overshoot_n, steady_state_error, rmse: N; overshoot_pct: %; "
             "settling_time: s; tangential_rmse: mm.", ""]
    for metric in SHOWN_METRICS:
        lines += [f"## {metric}", "", "| cell | " + " | ".join(ctrls) + " |",
                  "|---|" + "---|" * len(ctrls)]
        for g, by in groups.items():
            row = []
            for c in ctrls:
                m = by.get(c, {}).get("metrics", {}).get(metric)
                if metric == "tangential_rmse" and m and m.get("mean") is not None:
                    m = {"mean": m["mean"] * 1e3, "std": m["std"] * 1e3}
                row.append(fmt_cell(m, 3 if metric == "tangential_rmse" else 2))
            lines.append(f"| {g} | " + " | ".join(row) + " |")
        lines.append("")
    failed = [(k, f) for k, c in cells.items() for f in c["failed"]]
    if failed:
        lines += ["## Failed cases", ""] + [f"- {k} seed {f['seed']}: {f['status']}: {f['reason']}"
                                            for k, f in failed] + [""]
    return "\n".join(lines)


def plot_summary(summary: dict[str, Any], path: Path) -> Path:
    """Grouped bars (mean, std error bars) of the gated metrics per surface/profile, one bar per
    controller (a sweep: lines against the swept value); written as a PNG with the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cells = summary["cells"]
    if any(c.get("param") for c in cells.values()):
        return _plot_sweep(cells, path, plt)
    ctrls = list(dict.fromkeys(c["controller"] for c in cells.values()))  # in the matrix's order
    groups = sorted({k.rsplit("/", 1)[0] if not c.get("param") else
                     f"{c['surface']}/{c['profile']}/{c['param']}={c['value']:g}"
                     for k, c in cells.items()})
    units = {"overshoot_n": "N", "settling_time": "s", "rmse": "N"}
    fig, axes = plt.subplots(len(GATED_METRICS), 1, figsize=(max(6, 1.2 * len(groups) + 2), 9),
                             squeeze=False)
    x = np.arange(len(groups))
    w = 0.8 / max(1, len(ctrls))
    for ax, metric in zip(axes[:, 0], GATED_METRICS, strict=True):
        for j, c in enumerate(ctrls):
            means, stds = [], []
            for g in groups:
                parts = g.split("/")
                key = "/".join(parts[:2] + [c] + parts[2:])
                m = cells.get(key, {}).get("metrics", {}).get(metric, {})
                means.append(m.get("mean") if m.get("mean") is not None else np.nan)
                stds.append(m.get("std") if m.get("std") is not None else 0.0)
            ax.bar(x + (j - (len(ctrls) - 1) / 2) * w, means, w, yerr=stds, capsize=3, label=c)
        ax.set_ylabel(f"{metric} ({units[metric]})")
        ax.set_xticks(x, groups, rotation=30, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend()
    axes[0, 0].set_title(" vs ".join(ctrls) + " (mean ± std over seeds)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def _plot_sweep(cells: dict[str, Any], path: Path, plt: Any) -> Path:
    """A sweep: each gated metric against the swept value, one line (mean, std bars) per
    surface/profile/controller; the figure's size does not grow with the number of values."""
    import numpy as np

    lines: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    for c in cells.values():
        lines.setdefault(f"{c['surface']}/{c['profile']}/{c['controller']}", []).append((float(c["value"]), c))
    param = next(c["param"] for c in cells.values())
    values = sorted({v for pts in lines.values() for v, _ in pts})
    log_x = values[0] > 0 and values[-1] / values[0] > 20
    units = {"overshoot_n": "N", "settling_time": "s", "rmse": "N"}
    fig, axes = plt.subplots(len(GATED_METRICS), 1, figsize=(8, 9), sharex=True, squeeze=False)
    for ax, metric in zip(axes[:, 0], GATED_METRICS, strict=True):
        for label, pts in sorted(lines.items()):
            pts.sort(key=lambda p: p[0])
            m = [c.get("metrics", {}).get(metric, {}) for _, c in pts]
            mean = [x.get("mean") if x.get("mean") is not None else np.nan for x in m]
            std = [x.get("std") if x.get("std") is not None else 0.0 for x in m]
            ax.errorbar([v for v, _ in pts], mean, yerr=std, marker="o", ms=3, capsize=2, label=label)
        ax.set_ylabel(f"{metric} ({units[metric]})")
        ax.grid(alpha=0.3)
        if log_x:
            ax.set_xscale("log")
    axes[-1, 0].set_xlabel(param)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_title(f"sweep over {param} (mean ± std over seeds)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(results: Sequence[CaseResult], out: Path, meta: dict[str, Any],
                  plot: bool = True) -> dict[str, Any]:
    """summary.json, summary.md and (plot) comparison.png in out; returns the summary."""
    summary = summarize(results, meta)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "summary.json", summary, indent=1)  # temp file + rename; NaN/inf as null
    atomic_write_text(out / "summary.md", summary_markdown(summary))
    if not plot:
        return summary
    try:
        plot_summary(summary, out / "comparison.png")
    except Exception as exc:  # noqa: BLE001 - a plot problem must not lose the summary
        summary["meta"]["plot_error"] = str(exc)
    return summary


class ResumeError(CfpcError, ValueError):
    """--resume cannot continue this results.jsonl (it was written for other cases); for the user."""


def _record_case(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in (rec.get("case") or {}).items()}


def resumable(store: ResultStore, cases: Sequence[Case]) -> tuple[list[dict[str, Any]], list[CaseResult]]:
    """What --resume keeps of the store: (every complete record, to be written back; the results
    of this matrix's cases among them). A record whose key is a case of the matrix but whose case
    differs (another duration, parameters, controller config) raises ResumeError: its metrics are
    not this matrix's. Records of other cases are kept in the file and left out of the summary."""
    results_path = store.path
    recs = store.read()
    want = {c.key: json.loads(json.dumps(asdict(c))) for c in cases}  # as JSON holds it (lists, not tuples)
    mine: dict[str, CaseResult] = {}
    for rec in recs:
        case = want.get(rec["key"])
        if case is None:
            continue
        got = {k: v for k, v in _record_case(rec).items() if k in case}
        if got != {k: case[k] for k in got}:
            diff = ", ".join(f"{k} {got[k]!r} there, {case[k]!r} now" for k in got if got[k] != case[k])
            raise ResumeError(f"--resume: {results_path} holds {rec['key']} run with other settings ({diff}); "
                              "use a new --out, or drop --resume to start afresh")
        mine[rec["key"]] = _result_from_record(rec)
    return recs, list(mine.values())


def bench(cases: Sequence[Case], out: Path, jobs: int = 2, ray: str | None = None,
          on_result: Callable[[CaseResult], None] | None = None, resume: bool = False,
          on_start: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run cases into out/ and write the summary; returns it. resume: keep results.jsonl and run only
    the cases not in it (ResumeError if it holds one of them with other settings); otherwise a
    previous results.jsonl is renamed to results.<time>.jsonl (meta 'previous_results'), not
    deleted. On Ctrl-C / SIGTERM (KeyboardInterrupt) the summary of the finished cases is written
    (meta 'interrupted': true, no plot), then KeyboardInterrupt propagates. on_start(n_todo, n_done)
    is called once the cases to run are known."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out)
    kept: list[CaseResult] = []
    if resume:
        recs, kept = resumable(store, cases)
        store.open(resume=True, keep=recs)
    else:
        store.open(resume=False)
    previous = store.previous
    done_keys = {r.case.key for r in kept}
    todo = [c for c in cases if c.key not in done_keys]
    if on_start:
        on_start(len(todo), len(cases) - len(todo))
    base = {"n_cases": len(cases), "n_resumed": len(cases) - len(todo), "jobs": jobs, "ray": ray}
    if previous is not None:
        base["previous_results"] = previous.name
    t0 = time.perf_counter()
    new: list[CaseResult] = []

    def collect(r: CaseResult) -> None:
        new.append(r)
        if on_result:
            on_result(r)

    try:
        execute(todo, jobs=jobs, store=store, ray=ray, on_result=collect)
    except KeyboardInterrupt:  # summarise what finished (it is all in results.jsonl), then stop
        done = kept + new
        write_outputs(_in_order(done, cases), out, {**base, "n_done": len(done), "interrupted": True,
                                                    "wall_time_s": round(time.perf_counter() - t0, 2),
                                                    "n_failed": sum(r.status != "ok" for r in done)},
                      plot=False)
        raise
    wall = time.perf_counter() - t0
    results = _in_order(kept + new, cases)
    meta = {**base, "wall_time_s": round(wall, 2), "n_failed": sum(r.status != "ok" for r in results),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "git": git_rev()}
    return write_outputs(results, out, meta)


def _in_order(results: Sequence[CaseResult], cases: Sequence[Case]) -> list[CaseResult]:
    order = {c.key: i for i, c in enumerate(cases)}
    return sorted(results, key=lambda r: order.get(r.case.key, len(order)))


def _result_from_record(r: dict[str, Any]) -> CaseResult:
    names = {f.name for f in fields(Case)}
    kw = {k: v for k, v in r["case"].items() if k in names}
    kw["params"] = tuple(tuple(p) for p in kw.get("params") or ())
    return CaseResult(Case(**kw), r["status"], r.get("reason", ""), r.get("metrics"), r.get("wall_time", 0.0),
                      r.get("worker", 0))


def load_results(path: Path) -> list[CaseResult]:
    """CaseResults back from a results.jsonl (e.g. to re-summarise an interrupted matrix); a line cut
    by a kill is skipped."""
    return [_result_from_record(r) for r in read_records(Path(path))]


def git_rev() -> str | None:
    """HEAD of the source tree (with '+dirty' when it has changes), for provenance; None outside git."""
    import subprocess

    from cfpc_mj.resources import repo_root

    root = repo_root()
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "cfpc_mj", "scenarios"], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "")


def sweep(param: str, values: Sequence[float], out: Path, surfaces: Sequence[str] = ("plane",),
          profiles: Sequence[str] = ("constant",), controllers: Sequence[str] = DEFAULT_CONTROLLERS,
          seeds: int | Sequence[int] = 1, jobs: int = 2, ray: str | None = None,
          duration: float | None = None,
          on_result: Callable[[CaseResult], None] | None = None, resume: bool = False) -> dict[str, Any]:
    """Sweep one parameter over values on the same pool (or Ray). param: lam (1), f_lim (N),
    beta (1, the adaptation gain), k_e (N/m, true contact stiffness; the controller's nominal
    follows it by the scenario's factor), noise (N, force-noise std; torque std scaled alike),
    control_rate (Hz; 1/(rate * physics_dt) must be an integer). Cells are keyed
    surface/profile/controller/param=value. resume: as bench's."""
    cases = matrix(surfaces, profiles, controllers, seeds, duration, param, values)
    check_cases(cases)
    return bench(cases, out, jobs=jobs, ray=ray, on_result=on_result, resume=resume)
