"""`cfpc-bench tune SPEC --budget N`: the one tuning procedure every controller gets (issue 22).

A fixed-size random search on the tuning split of the protocol (experiments/splits.py), deterministic for
a seed: candidate 0 is the controller's defaults, candidates 1..N-1 are drawn log-uniformly in each
tuned parameter's range. The ranges: `--range key=lo:hi` when given (only those are searched), else the
parameter class's `TUNE` mapping (field -> (low, high)) when it declares one, else every float field with
a default > 0, from default / 4 to default x 4. Every candidate runs every tuning scenario and seed through
the one run path (case.run_case, the process pool); it is ranked by (failed runs, overshoot over the 2 % bound or not,
then settling time under the bound or overshoot over it): the fastest settling that holds 2 % true-force
overshoot on every run. The record (tuning.json) says what was seen: the scenarios, seeds and budget,
every candidate's numbers, the best parameters (also params.yaml, for --controller-config).
"""

from __future__ import annotations

import dataclasses
import math
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cfpc_mj.errors import CfpcError
from cfpc_mj.experiments.bench import execute
from cfpc_mj.experiments.case import Case, CaseResult
from cfpc_mj.experiments.splits import Split
from cfpc_mj.outputs import atomic_write_json, atomic_write_text

#: The true-force overshoot bound of the objective (%): the benchmark's "no overshoot".
OVERSHOOT_BOUND_PCT = 2.0
RANGE_FACTOR = 4.0
OBJECTIVE = ("rank by (runs failed, overshoot over 2 % or not, settling time when under it else overshoot): "
             "the fastest settling that holds 2 % true-force overshoot on every tuning run")


@dataclass(frozen=True)
class TuneCase(Case):
    """One tuning run: a bench Case (its params: the candidate's parameter set) and the candidate's index."""

    candidate: int = 0

    @property
    def cell(self) -> str:
        return f"{super().cell}/candidate{self.candidate}"

    @property
    def key(self) -> str:
        return f"{self.cell}#seed{self.seed}"


class TuningError(CfpcError, ValueError):
    """The tuning cannot run as asked (no tunable parameter, a bad range); the message is for the user."""


def search_space(spec, ranges: dict[str, tuple[float, float]] | None = None) -> dict[str, tuple[float, float]]:
    """field -> (low, high) of a registry.ControllerSpec's tuned parameters (see the module doc)."""
    if spec.params_type is None:
        raise TuningError(f"controller {spec.name!r} has no parameter dataclass: nothing to tune")
    hints = typing.get_type_hints(spec.params_type)
    fields = {f.name for f in dataclasses.fields(spec.params_type)}
    declared = getattr(spec.params_type, "TUNE", None)
    if ranges:  # the user's ranges are the space
        space = {}
    elif isinstance(declared, dict) and declared:
        space = {k: (float(lo), float(hi)) for k, (lo, hi) in declared.items()}
    else:
        defaults = spec.params()
        space = {}
        for name in sorted(fields):
            v = getattr(defaults, name)
            if hints.get(name) is float and isinstance(v, float) and math.isfinite(v) and v > 0:
                space[name] = (v / RANGE_FACTOR, v * RANGE_FACTOR)
    for k, (lo, hi) in (ranges or {}).items():
        space[k] = (float(lo), float(hi))
    bad = [k for k in space if k not in fields]
    if bad:
        raise TuningError(f"controller {spec.name!r} has no parameter {', '.join(bad)}; its parameters: "
                          f"{', '.join(sorted(fields))}")
    for k, (lo, hi) in space.items():
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise TuningError(f"range of {k!r}: need 0 < low <= high, got {lo:g}:{hi:g}")
    if not space:
        raise TuningError(f"controller {spec.name!r} has no float parameter > 0 to tune; give --range key=lo:hi")
    return space


def parse_ranges(items: Sequence[str] | None) -> dict[str, tuple[float, float]]:
    """['kp=1e-4:1e-2'] -> {'kp': (1e-4, 1e-2)}; TuningError for a malformed item."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or []:
        key, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2 and key.strip()):
                raise ValueError
            out[key.strip()] = (float(lo), float(hi))
        except ValueError:
            raise TuningError(f"--range {item!r}: expected key=low:high, e.g. kp=1e-4:1e-2") from None
    return out


def candidates(spec, space: dict[str, tuple[float, float]], budget: int, seed: int = 0) -> list[dict[str, Any]]:
    """`budget` parameter sets: the defaults first, then log-uniform draws (an int field rounded)."""
    if budget < 1:
        raise TuningError(f"--budget must be >= 1, got {budget}")
    hints = typing.get_type_hints(spec.params_type)
    rng = np.random.default_rng(seed)
    defaults = spec.params()
    out: list[dict[str, Any]] = [{k: getattr(defaults, k) for k in space}]
    for _ in range(budget - 1):
        c: dict[str, Any] = {}
        for k, (lo, hi) in space.items():
            v = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
            c[k] = int(round(v)) if hints.get(k) is int else v
        out.append(c)
    return out


def score(results: Sequence[CaseResult]) -> dict[str, Any]:
    """A candidate's numbers over its tuning runs: runs, failed (robustness maps' definition), mean
    overshoot % and settling s over the runs that completed, and the rank key."""
    from cfpc_mj.experiments.robustness import classify

    failed, os_, st = 0, [], []
    for r in results:
        bad, _, _ = classify(r.status, r.metrics, 10.0 if r.metrics is None else
                             float(r.metrics.get("f_desired_at_contact") or 10.0))
        failed += bad or r.status != "ok"
        if r.metrics is not None and r.status in ("ok", "degraded"):
            for arr, k in ((os_, "overshoot_pct"), (st, "settling_time")):
                v = r.metrics.get(k)
                if v is not None and math.isfinite(v):
                    arr.append(float(v))
    overshoot = float(np.mean(os_)) if os_ else math.inf
    settling = float(np.mean(st)) if st else math.inf
    under = overshoot <= OVERSHOOT_BOUND_PCT
    return {"runs": len(results), "failed": int(failed), "overshoot_pct": overshoot if os_ else None,
            "settling_time": settling if st else None,
            "key": [int(failed), 0 if under else 1, settling if under else overshoot]}


def tune(spec_name: str, split: Split, budget: int, out: Path, jobs: int = 2, seed: int = 0,
         ranges: dict[str, tuple[float, float]] | None = None, params: dict[str, Any] | None = None,
         on_result: Callable[[CaseResult], None] | None = None) -> dict[str, Any]:
    """Tune controller `spec_name` on the split's tuning scenarios; write out/tuning.json and
    out/params.yaml; return the record."""
    from cfpc_mj.controllers.registry import resolve

    spec = resolve(spec_name, params or {})
    space = search_space(spec, ranges)
    cands = candidates(spec, space, budget, seed)
    cases: list[Case] = []
    for i, c in enumerate(cands):
        overrides = tuple(sorted({**(params or {}), **c}.items()))
        for scn in split.tuning_scenarios:
            for sd in split.tuning_seeds:
                cases.append(TuneCase(scn, split.tuning_profile, spec_name, sd, split.tuning_duration,
                                      params=overrides, candidate=i))
    check = spec.with_overrides(cands[-1])  # a drawn value the dataclass refuses fails now, not in every case
    check.build()
    t0 = time.perf_counter()
    results = execute(cases, jobs=jobs, on_result=on_result)
    by: dict[int, list[CaseResult]] = {}
    for r in results:
        by.setdefault(r.case.candidate, []).append(r)
    rows = [{"candidate": i, "params": cands[i], **score(by.get(i, []))} for i in range(len(cands))]
    best = min(rows, key=lambda r: (r["key"], r["candidate"]))
    record = {
        "version": 1, "controller": spec_name, "split": "tuning", "splits_file": split.path,
        "scenarios": list(split.tuning_scenarios), "seeds": list(split.tuning_seeds),
        "profile": split.tuning_profile, "duration": split.tuning_duration, "budget": budget, "seed": seed,
        "space": {k: list(v) for k, v in space.items()}, "objective": OBJECTIVE, "candidates": rows,
        "best": {"candidate": best["candidate"], "params": best["params"]},
        "wall_time_s": round(time.perf_counter() - t0, 1), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "tuning.json", record, indent=1)
    atomic_write_text(out / "params.yaml", yaml.safe_dump({**(params or {}), **best["params"]}, sort_keys=True))
    return record


def load_record(path: Path) -> dict[str, Any]:
    """A tuning.json (a file, or the folder `tune` wrote); TuningError if unreadable."""
    import json

    p = Path(path)
    p = p / "tuning.json" if p.is_dir() else p
    try:
        rec = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise TuningError(f"tuning record {p}: not readable JSON ({' '.join(str(exc).split())})") from None
    if not isinstance(rec, dict) or not isinstance(rec.get("scenarios"), list) or "best" not in rec:
        raise TuningError(f"tuning record {p}: not a record written by `cfpc-bench tune` (no scenarios / best)")
    return rec


__all__ = ["OBJECTIVE", "TuningError", "candidates", "load_record", "parse_ranges", "score", "search_space", "tune"]
