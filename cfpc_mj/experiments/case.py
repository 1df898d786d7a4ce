"""One case and the one path that runs it, for every many-case command (bench, sweep, robustness, report).

A `Case` is one closed-loop run: a built-in scenario (or a YAML path), one controller spec, one force
profile, one sensor-noise seed, and optionally one swept parameter. `run_case(case)` builds everything
from the case inside the worker (scenario, controller, backend, kinematics, estimator), runs it, computes
the metrics and returns a `CaseResult`, so a case gives the same numbers alone, in the process pool or on
Ray. A command that needs more from a run subclasses `Case` and overrides its hooks:

    make_scenario()                    the scenario to run (bench: the case's; robustness: the grid point's world)
    run_options(scn)                   extra keyword arguments of loop.runner.run (e.g. an early stop)
    result(res, metrics, spec, scn, opts) the CaseResult (a subclass with the command's extras)
    failed(reason, wall_time, scn)     the result of a case that raised (scn: None if it was not built)

Units follow metrics.py: forces N, times s.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: Sweepable scenario fields; any other name is a parameter of the swept controller(s).
SCENARIO_PARAMS = ("k_e", "noise", "control_rate")


@dataclass(frozen=True)
class Case:
    """One run. surface: built-in scenario name or YAML path; profile: 'constant' | 'variable';
    controller: a controller spec (registry: a name, module:Name or file.py:Name); seed: sensor-noise
    seed; duration: simulated s (None: scenario's); param/value: one swept parameter (a scenario
    field of SCENARIO_PARAMS or a parameter of the controller) or None; params: the controller's
    parameter overrides ((key, value) pairs, values as strings or typed); controller_config: a YAML
    file of controller parameters."""

    surface: str
    profile: str
    controller: str
    seed: int
    duration: float | None = None
    param: str | None = None
    value: float | None = None
    params: tuple[tuple[str, Any], ...] = ()
    controller_config: str | None = None

    @property
    def label(self) -> str:
        """The controller's name in cell keys: the spec for a registered name, else the part after ':'."""
        return self.controller.rpartition(":")[2] if ":" in self.controller else self.controller

    @property
    def cell(self) -> str:
        """Cell key: surface/profile/controller[/param=value] (seeds are aggregated in a cell)."""
        surf = Path(self.surface).stem if self.surface.endswith((".yaml", ".yml")) else self.surface
        key = f"{surf}/{self.profile}/{self.label}"
        return key if self.param is None else f"{key}/{self.param}={self.value:g}"

    @property
    def key(self) -> str:
        return f"{self.cell}#seed{self.seed}"

    # -- hooks (see the module doc) ------------------------------------------------------------------
    def make_scenario(self):
        """The scenario this case runs."""
        return build_scenario(self)

    def run_options(self, scn) -> dict[str, Any]:
        """Extra keyword arguments of loop.runner.run for this case (none for a bench case)."""
        del scn
        return {}

    def result(self, res, metrics, spec, scn, options: dict[str, Any]) -> CaseResult:
        """The result of a completed run (res: loop.runner.RunResult; metrics: analysis.metrics.Metrics)."""
        del spec, scn, options
        return CaseResult(self, metrics.status, res.reason or metrics.status_reason, asdict(metrics))

    def failed(self, reason: str, wall_time: float, scn=None) -> CaseResult:
        """The result of a case that raised (its scenario or controller could not be built, or the run crashed)."""
        del scn
        return CaseResult(self, "failed", reason, None, wall_time)


@dataclass
class CaseResult:
    """What one case produced. status: 'ok' | 'no-contact' | 'degraded' (metrics.py's verdicts on a
    completed run) | 'unstable' | 'protective-stop' | 'failed'; metrics: Metrics as a dict
    (None if the case raised); wall_time: s of the run itself."""

    case: Case
    status: str
    reason: str = ""
    metrics: dict[str, Any] | None = None
    wall_time: float = 0.0
    worker: int = field(default_factory=os.getpid)

    def to_record(self) -> dict[str, Any]:
        rec = asdict(self)
        rec["cell"] = self.case.cell
        rec["key"] = self.case.key
        return rec


def build_scenario(case: Case):
    """The scenario of a case: the built-in (or file) scenario with seed, duration and any swept
    scenario field applied. Raises ScenarioError / ValueError for impossible cases."""
    from cfpc_mj.scene.scenario import load_scenario

    scn = load_scenario(case.surface)
    d = scn.model_dump()
    d["seed"] = int(case.seed)
    if case.duration is not None:
        d["timing"] = {**d["timing"], "duration": float(case.duration)}
    if case.param == "k_e":
        d["surface"] = {**d["surface"], "k_e": float(case.value)}
    elif case.param == "noise":  # force std (N); torque std scaled in proportion
        noise_force, noise_torque = scn.sensor.noise_std()  # effective (profile resolved)
        ratio = float(case.value) / noise_force if noise_force > 0 else 0.0
        d["sensor"] = {**d["sensor"], "noise_force": float(case.value),
                       "noise_torque": noise_torque * ratio if ratio else 0.0}
    elif case.param == "control_rate":
        d["timing"] = {**d["timing"], "control_rate": float(case.value)}
    return type(scn).model_validate(d)


def with_overrides(scn, overrides: tuple[tuple[str, Any], ...]):
    """The scenario with dotted-path overrides applied (("surface.k_e", 1e5), ("robot", {...}): a value
    replaces the whole field it names) and validated again; the scenario itself when there are none."""
    if not overrides:
        return scn
    d = scn.model_dump()
    for dotted, value in overrides:
        node = d
        *head, last = dotted.split(".")
        for k in head:
            node = node[k]
        node[last] = value
    return type(scn).model_validate(d)


def build_controller(case: Case, scn=None):
    """The controller of a case (a registry.ControllerSpec): its config file, its params, then a swept
    controller parameter. Raises ControllerError for a bad spec or parameter."""
    from cfpc_mj.controllers.registry import resolve

    del scn  # scenario-dependent parts reach the controller through its ControlContext
    spec = resolve(case.controller, dict(case.params), case.controller_config)
    if case.param is not None and case.param not in SCENARIO_PARAMS:
        spec = spec.with_overrides({case.param: case.value})
    return spec


def _run_one(scn, ctrl, profile: str, **options: Any):
    """The run itself (a seam for tests)."""
    from cfpc_mj.loop.runner import run

    return run(scn, ctrl, profile, **options)


def run_case(case: Case) -> CaseResult:
    """Run one case from scratch through its hooks; never raises but for Ctrl-C (a crash becomes status
    'failed' with its reason; an interrupted run is not a result: it is not recorded, so --resume runs
    it again). Module-level and picklable: the pool's and Ray's workers call it."""
    t0 = time.perf_counter()
    scn = None
    try:
        from cfpc_mj.analysis.metrics import compute_metrics

        scn = case.make_scenario()
        spec = build_controller(case, scn)
        options = case.run_options(scn)
        res = _run_one(scn, spec, case.profile, **options)
        if res.status == "failed" and res.reason.startswith("interrupted"):
            raise KeyboardInterrupt  # Ctrl-C stopped the run: not a result (--resume runs it again)
        out = case.result(res, compute_metrics(res.trace, res.status), spec, scn, options)
        out.wall_time = time.perf_counter() - t0
        return out
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - any crash is a failed case, the matrix goes on
        return case.failed(f"{type(exc).__name__}: {exc}", time.perf_counter() - t0, scn)


__all__ = ["SCENARIO_PARAMS", "Case", "CaseResult", "build_controller", "build_scenario", "run_case",
           "with_overrides"]
