"""Robustness maps (issue 11, item 6): where each controller fails, over a grid of world conditions.

The grid, per controller: scenario (surface) x sensor (a profile name, `idealised`, `scenario`, or a
force-noise sigma in N) x sensor lag (control ticks) x robot (servo) profile x true contact stiffness
k_e (N/m) x approach speed (m/s) x seeds. Every grid point is one `RobustCase` (a bench.Case with the
grid coordinates and the episode's shortening), run on bench's machinery (`bench.execute`: the shared
process pool or Ray; every finished case appended at once to `results.jsonl`).

Episodes are shortened to what each failure needs: start `start_height` above the nominal surface,
approach at the grid's speed, `dwell` s in contact, then a traverse of `traverse_length` m (on the
stepped surface centred on the step, elsewhere from the scenario's own s_start); the duration is what
that takes plus `slack`. A run is stopped as soon as it has failed (`FailureWatch`, through
runner.run's `stop_when` hook), so a failing run costs only the time to its failure.

Failure (a run fails when any holds; the same quantities as metrics.py, true contact force along the
tool axis smoothed over 20 ms, `f_d_max` = the largest desired force of the profile):
- `unstable`: the loop stopped the run (non-finite state, or |F| over the safety limit);
- `error`: the controller or the backend raised (status 'failed'), or the case crashed;
- `peak`: peak force after first contact > DEGRADED_PEAK_RATIO (1.5) x f_d_max (metrics' 'degraded');
- `contact_lost`: metrics.contact_losses > 0: after first contact (force > 1 N) the force fell below
  0.2 N, at any time in the dwell or the traverse (metrics' 'degraded');
- `overshoot`: metrics.overshoot_pct > OVERSHOOT_LIMIT_PCT (2 %): the largest force error in the
  engagement window (first contact to the start of the traverse) over the desired force there;
- `no_contact`: the force never exceeded 1 N within the episode (the tool never touched), or the
  traverse never began (contact too late; metrics' 'no-contact').
Every cause that holds is recorded (`causes`); `cause` is the first one reached in time when the run
was stopped early, else the first of CAUSES that holds.

Outputs in `out/`: results.jsonl (one record per finished case), grid.json (the grid), failure maps
`failure-<controller>-<y>-by-<x>.png`, envelope.md and envelope.json (per controller and grid value:
runs, failure rate, causes). Units: N, m, s; speeds in the tables in mm/s.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from cfpc_mj.controllers.presets import with_role
from cfpc_mj.errors import CfpcError
from cfpc_mj.experiments.bench import execute
from cfpc_mj.experiments.case import Case, CaseResult
from cfpc_mj.experiments.store import ResultStore, read_records
from cfpc_mj.outputs import atomic_savefig, atomic_write_json, atomic_write_text

#: Grid dimensions (names used by --axes and in the tables) -> RobustCase field.
DIMENSIONS: dict[str, str] = {"scenario": "surface", "sensor": "sensor", "lag": "lag", "robot": "robot",
                              "k_e": "k_e", "speed": "speed"}
#: Failure causes, in priority order (when none was reached first in time).
CAUSES = ("unstable", "error", "peak", "contact_lost", "overshoot", "no_contact")
OVERSHOOT_LIMIT_PCT = 2.0
#: Sensor values that are not profile names: the project's idealised sensor, or the scenario's own.
SENSOR_IDEALISED = "idealised"
SENSOR_SCENARIO = "scenario"
ROBOT_SCENARIO = "scenario"

DEFAULT_CONTROLLERS = with_role("robustness")  # controllers/presets.py
#: The four primitive surfaces in the paper's world: the grid's sensor and robot dimensions make the
#: realistic world from them (the `-ur5e` scenarios are these with the UR5e robot and built-in sensor).
DEFAULT_SURFACES = ("plane", "slope", "curved", "stepped")
DEFAULT_SENSORS = ("nrs-6050-d80", "robotiq-ft300", "ur-e-builtin")
DEFAULT_LAGS = (1, 3)
DEFAULT_ROBOTS = ("ideal", "ur5e")
DEFAULT_K_E = (2.0e4, 8.0e4)
#: A k_e or approach speed of 0 keeps the scenario's own value.
SCENARIO_VALUE = 0.0
DEFAULT_SPEEDS = (0.01, 0.02)
DEFAULT_SEEDS = 6
DEFAULT_AXES = (("lag", "sensor"), ("speed", "robot"), ("k_e", "scenario"))


class GridError(CfpcError, ValueError):
    """The grid cannot be run as given (unknown name, empty dimension); the message is for the user."""


@dataclass(frozen=True)
class Episode:
    """How each run is shortened. start_height: start above the nominal surface (m); dwell: s in
    contact before the traverse; traverse_length: m of traverse; slack: s added to the duration;
    early_stop: stop a run once it has failed; stop_every: ticks between the early-stop checks."""

    start_height: float = 0.01
    dwell: float = 1.0
    traverse_length: float = 0.03
    slack: float = 0.3
    early_stop: bool = True
    stop_every: int = 25


@dataclass(frozen=True)
class RobustCase(Case):
    """One grid point: a bench.Case (surface = scenario, profile, controller, seed, params) plus the
    world: sensor (profile name, 'idealised', 'scenario' or a noise sigma in N as text), lag (ticks),
    robot (profile name or 'scenario'), k_e (N/m), speed (approach, m/s), and the episode."""

    sensor: str = SENSOR_SCENARIO
    lag: int = 1
    robot: str = ROBOT_SCENARIO
    k_e: float = 2.0e4
    speed: float = 0.01
    episode: Episode = Episode()

    @property
    def cell(self) -> str:
        """The grid point without the seed: controller/scenario/sensor/lag/robot/k_e/speed."""
        surf = Path(self.surface).stem if self.surface.endswith((".yaml", ".yml")) else self.surface
        return (f"{self.label}/{surf}/{self.sensor}/lag{self.lag}/{self.robot}/ke{self.k_e:g}/"
                f"v{self.speed * 1e3:g}mm")

    @property
    def key(self) -> str:
        return f"{self.cell}#seed{self.seed}"

    def coord(self, dim: str) -> Any:
        """The case's value along grid dimension `dim` (a DIMENSIONS name)."""
        return getattr(self, DIMENSIONS[dim])

    # -- case.run_case's hooks: the grid point's world, an early stop, the failure classification --------
    def make_scenario(self):
        return build_robust_scenario(self)

    def run_options(self, scn) -> dict[str, Any]:
        watch = FailureWatch(f_desired_max(scn, self.profile))
        return {"stop_when": watch if self.episode.early_stop else None, "stop_every": self.episode.stop_every}

    def result(self, res, metrics, spec, scn, options: dict[str, Any]) -> RobustResult:
        watch = options["stop_when"]
        m = asdict(metrics)
        failed, cause, causes = classify(res.status, m, f_desired_max(scn, self.profile),
                                         watch.cause if watch is not None else "")
        stopped = float(res.trace["t"][-1]) if res.status == "stopped" and res.trace.n else None
        return RobustResult(self, metrics.status, res.reason or metrics.status_reason, m, failed=failed,
                            cause=cause, causes=causes, stopped_at=stopped, sim_time=scn.timing.duration)

    def failed(self, reason: str, wall_time: float, scn=None) -> RobustResult:
        return RobustResult(self, "failed", reason, None, wall_time, failed=True, cause="error", causes=["error"],
                            sim_time=scn.timing.duration if scn is not None else 0.0)


@dataclass
class RobustResult(CaseResult):
    """A CaseResult with the failure classification: failed, cause (the first), causes (all that
    hold), stopped_at (simulated s where the early stop ended the run, None if it ran out), sim_time
    (simulated s of the episode as planned)."""

    failed: bool = False
    cause: str = ""
    causes: list[str] = field(default_factory=list)
    stopped_at: float | None = None
    sim_time: float = 0.0


@dataclass(frozen=True)
class Grid:
    """The robustness grid. controllers: specs (registry); scenarios: names or YAML paths; sensors,
    lags (ticks), robots, k_e (N/m), speeds (m/s): the values of each dimension; seeds: a count
    (0..N-1) or explicit seeds; profile: the force profile; params: controller overrides."""

    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    scenarios: tuple[str, ...] = DEFAULT_SURFACES
    sensors: tuple[str, ...] = DEFAULT_SENSORS
    lags: tuple[int, ...] = DEFAULT_LAGS
    robots: tuple[str, ...] = DEFAULT_ROBOTS
    k_e: tuple[float, ...] = DEFAULT_K_E
    speeds: tuple[float, ...] = DEFAULT_SPEEDS
    seeds: int | tuple[int, ...] = DEFAULT_SEEDS
    profile: str = "constant"
    params: tuple[tuple[str, Any], ...] = ()
    episode: Episode = Episode()

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)

    def dims(self) -> dict[str, tuple]:
        """Values of every grid dimension (DIMENSIONS order), seeds and controllers aside."""
        return {"scenario": self.scenarios, "sensor": self.sensors, "lag": self.lags, "robot": self.robots,
                "k_e": self.k_e, "speed": self.speeds}

    @property
    def size(self) -> int:
        """Number of runs: the product of every dimension's length, controllers and seeds."""
        n = len(self.controllers) * len(self.seed_list)
        for vals in self.dims().values():
            n *= len(vals)
        return n

    def cases(self) -> list[RobustCase]:
        """Every run of the grid (controllers outermost, seeds innermost)."""
        return [RobustCase(surface=s, profile=self.profile, controller=c, seed=sd, params=self.params,
                           sensor=str(se), lag=int(lg), robot=r, k_e=float(k), speed=float(v),
                           episode=self.episode)
                for c in self.controllers for s in self.scenarios for se in self.sensors for lg in self.lags
                for r in self.robots for k in self.k_e for v in self.speeds for sd in self.seed_list]

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["seeds"] = self.seed_list
        d["size"] = self.size
        return d


# -- building a case's scenario ---------------------------------------------------------------------
def sensor_section(value: str, scn_sensor: dict[str, Any], lag: int) -> dict[str, Any]:
    """The scenario's `sensor:` section for a grid sensor value: a profile name (its figures alone), the
    idealised sensor, the scenario's own, or a force-noise sigma (N; torque noise scaled alike)."""
    from cfpc_mj.scene.scenario import SENSOR_PROFILE_NAMES, SensorCfg

    if value == SENSOR_SCENARIO:
        return {**scn_sensor, "lag_ticks": lag}
    if value == SENSOR_IDEALISED:
        return {"lag_ticks": lag}
    if value in SENSOR_PROFILE_NAMES:
        return {"profile": value, "lag_ticks": lag}
    sigma = _as_sigma(value)
    if sigma is None:
        raise GridError(f"unknown sensor {value!r}; allowed: {', '.join(SENSOR_PROFILE_NAMES)}, "
                        f"{SENSOR_IDEALISED}, {SENSOR_SCENARIO} or a force-noise sigma in N (e.g. 1.5)")
    noise_force, noise_torque = SensorCfg.model_validate(scn_sensor).noise_std()
    ratio = sigma / noise_force if noise_force > 0 else 0.0
    return {**scn_sensor, "noise_force": sigma, "noise_torque": noise_torque * ratio if ratio else 0.0,
            "lag_ticks": lag}


def _as_sigma(value: str) -> float | None:
    try:
        x = float(value)
    except ValueError:
        return None
    return x if math.isfinite(x) and x >= 0 else None


def build_robust_scenario(case: RobustCase):
    """The scenario of a grid point: the case's scenario with seed, sensor and lag, robot profile (the
    control rate lowered to the robot's control-box rate when it is slower, e.g. ur5-cb3's 125 Hz),
    k_e, approach speed, and the shortened episode (path s range, start height, dwell, duration).
    Raises GridError / ScenarioError / ValueError for impossible cases."""
    from cfpc_mj.experiments.case import build_scenario
    from cfpc_mj.scene.scenario import ROBOT_PROFILES

    scn = build_scenario(Case(case.surface, case.profile, case.controller, case.seed))
    d = scn.model_dump()
    d["sensor"] = sensor_section(case.sensor, d["sensor"], case.lag)
    if case.robot != ROBOT_SCENARIO:
        if case.robot not in ROBOT_PROFILES:
            raise GridError(f"unknown robot profile {case.robot!r}; allowed: {', '.join(ROBOT_PROFILES)} or "
                            f"{ROBOT_SCENARIO}")
        d["robot"] = {"profile": case.robot}
        cycle = ROBOT_PROFILES[case.robot]["cycle_hz"]
        if ROBOT_PROFILES[case.robot]["servo"] != "ideal" and d["timing"]["control_rate"] > cycle:
            d["timing"] = {**d["timing"], "control_rate": float(cycle)}
    if case.k_e != SCENARIO_VALUE:
        d["surface"] = {**d["surface"], "k_e": float(case.k_e)}
    ep, path = case.episode, dict(d["path"])
    length = ep.traverse_length
    if d["surface"]["kind"] == "stepped":
        s0 = d["surface"]["step_at"] - 0.5 * length
    else:
        s0 = path["s_start"]
    path.update(s_start=s0, s_end=s0 + length, start_height=ep.start_height, dwell=ep.dwell)
    if case.speed != SCENARIO_VALUE:
        path["approach_speed"] = float(case.speed)
    d["path"] = path
    d["timing"] = {**d["timing"], "duration": min(600.0, episode_duration(path, d["surface"]["offset"], ep))}
    return type(scn).model_validate(d)


def episode_duration(path: dict[str, Any], offset: float, ep: Episode) -> float:
    """Simulated s an episode needs: the approach to the true surface (start height + |offset| + 2 mm,
    on the speed ramp), the dwell, the traverse, and the slack."""
    v, ramp = path["approach_speed"], path["approach_ramp"]
    dist = path["start_height"] + abs(offset) + 0.002
    t_touch = dist / v + 0.5 * ramp if dist > 0.5 * v * ramp else math.sqrt(2 * dist * ramp / v)
    return t_touch + path["dwell"] + (path["s_end"] - path["s_start"]) / path["traverse_speed"] + ep.slack


def f_desired_max(scn, profile: str) -> float:
    """Largest desired force of the profile (N): its largest knot plus the sine's amplitude."""
    prof = scn.profiles[profile]
    return max(f for _, f in prof.knots) + (prof.sine.amplitude if prof.sine else 0.0)


# -- early stop and classification ------------------------------------------------------------------
class FailureWatch:
    """runner.run's `stop_when`: returns a reason as soon as the trace so far has failed (peak over
    peak_ratio x f_d_max N, contact lost after first contact, overshoot over overshoot_pct %), with
    metrics.py's definitions on the filled rows (the 20 ms causal average of the true force is causal,
    so a failure seen on a prefix is a failure of the whole run). `cause` keeps the failing criterion."""

    def __init__(self, f_d_max: float, overshoot_pct: float = OVERSHOOT_LIMIT_PCT,
                 peak_ratio: float | None = None) -> None:
        from cfpc_mj.analysis.metrics import DEGRADED_PEAK_RATIO

        self.f_d_max = f_d_max
        self.overshoot_pct = overshoot_pct
        self.peak_ratio = DEGRADED_PEAK_RATIO if peak_ratio is None else peak_ratio
        self.cause = ""
        self._i0: int | None = None
        self._k = 0
        self._in_contact = True

    def __call__(self, trace: Any, n: int) -> str:
        import numpy as np

        from cfpc_mj.analysis.metrics import CONTACT_OFF_N, CONTACT_ON_N, SMOOTH_S, smooth

        dt = float(trace.meta.get("control_dt", 0.002))
        f = smooth(np.nan_to_num(trace["f_true"][:n]), max(1, int(round(SMOOTH_S / dt))))
        t = trace["t"]
        if self._i0 is None:
            on = np.nonzero(f > CONTACT_ON_N)[0]
            if len(on) == 0:
                return ""
            self._i0 = self._k = int(on[0])
        i0 = self._i0
        peak = float(np.max(f[i0:]))
        if self.f_d_max > 0 and peak > self.peak_ratio * self.f_d_max:
            self.cause = "peak"
            return (f"peak force {peak:.1f} N over {self.peak_ratio:g} x the desired {self.f_d_max:.1f} N "
                    f"(t = {t[n - 1]:.3f} s)")
        for k in range(self._k, n):
            x = f[k]
            if self._in_contact and x < CONTACT_OFF_N:
                self.cause = "contact_lost"
                return f"contact lost after first contact (force {x:.2f} N < {CONTACT_OFF_N} N at t = {t[k]:.3f} s)"
            if not self._in_contact and x > CONTACT_ON_N:
                self._in_contact = True
        self._k = n
        f_d = trace["f_des"]
        f_d0 = float(f_d[i0])
        engage = trace["phase"][i0:n] < 2  # before the traverse starts (metrics' engagement window)
        if f_d0 > 0 and np.any(engage):
            os_n = float(np.max((f[i0:n] - f_d[i0:n])[engage]))
            if 100.0 * os_n / f_d0 > self.overshoot_pct:
                self.cause = "overshoot"
                return (f"true-force overshoot {100.0 * os_n / f_d0:.1f} % over {self.overshoot_pct:g} % "
                        f"(t = {t[n - 1]:.3f} s)")
        return ""


def classify(status: str, metrics: dict[str, Any] | None, f_d_max: float, first: str = "",
             overshoot_pct: float = OVERSHOOT_LIMIT_PCT) -> tuple[bool, str, list[str]]:
    """(failed, cause, causes) of a run from the loop's status ('ok' | 'unstable' | 'failed' |
    'stopped') and its metrics (dict of metrics.Metrics; None when the case crashed). first: the cause
    the early stop saw first (it leads and is always among causes)."""
    from cfpc_mj.analysis.metrics import DEGRADED_PEAK_RATIO

    causes: list[str] = []
    if status == "unstable":
        causes.append("unstable")
    if status == "failed" or metrics is None:
        causes.append("error")
    if metrics is not None:
        peak = _f(metrics.get("peak_force_n"))
        if math.isfinite(peak) and f_d_max > 0 and peak > DEGRADED_PEAK_RATIO * f_d_max:
            causes.append("peak")
        if (metrics.get("contact_losses") or 0) > 0:
            causes.append("contact_lost")
        if _f(metrics.get("overshoot_pct")) > overshoot_pct:
            causes.append("overshoot")
        # never touched, or touched too late for the traverse to begin (metrics.py's no-contact)
        if not math.isfinite(_f(metrics.get("t_first_contact"))) or metrics.get("status") == "no-contact":
            causes.append("no_contact")
    if first and first not in causes:
        causes.append(first)
    causes.sort(key=CAUSES.index)
    cause = first or (causes[0] if causes else "")
    return bool(causes), cause, causes


def _f(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


# -- checking, running, resuming --------------------------------------------------------------------
def check_grid(grid: Grid, axes: Sequence[tuple[str, str]] = ()) -> None:
    """Fail early (GridError, ScenarioError, ControllerError, ValueError) on an empty dimension, an
    unknown scenario, controller, sensor or robot profile, bad axes, or an impossible grid point."""
    from cfpc_mj.experiments.case import build_controller
    from cfpc_mj.scene.scenario import load_scenario

    empty = [name for name, vals in {"controllers": grid.controllers, "seeds": grid.seed_list,
                                     **grid.dims()}.items() if not vals]
    if empty:
        raise GridError(f"the grid is empty: no values for {', '.join(empty)}")
    for x, y in axes:
        for a in (x, y):
            if a not in DIMENSIONS:
                raise GridError(f"unknown grid dimension {a!r} in --axes; allowed: {', '.join(DIMENSIONS)}")
        if x == y:
            raise GridError(f"--axes needs two different dimensions, got {x},{y}")
    if any(v < 0 for v in grid.speeds) or any(k < 0 for k in grid.k_e) or any(lg < 0 for lg in grid.lags):
        raise GridError("speeds and k_e must be > 0 (0: the scenario's own) and lags >= 0")
    for s in grid.scenarios:
        scn = load_scenario(s)
        if grid.profile not in scn.profiles:
            raise GridError(f"scenario {s!r} has no profile {grid.profile!r}; it has: {', '.join(scn.profiles)}")
    for c in grid.controllers:
        build_controller(Case(grid.scenarios[0], grid.profile, c, 0, params=grid.params)).build()
    # one case per value of every dimension (the other dimensions at their first value) builds its scenario
    first = grid.cases()[0]
    for fname, vals in (("surface", grid.scenarios), ("sensor", grid.sensors), ("lag", grid.lags),
                        ("robot", grid.robots), ("k_e", grid.k_e), ("speed", grid.speeds)):
        for v in vals:
            import dataclasses

            case = dataclasses.replace(first, **{fname: v})
            try:
                build_robust_scenario(case)
            except GridError:
                raise
            except Exception as exc:
                errs = getattr(exc, "errors", None)
                if callable(errs):  # pydantic: name the field and what is allowed
                    e = errs()[0]
                    why = f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}"
                else:
                    why = str(exc).splitlines()[0]
                raise GridError(f"grid point {case.cell}: {why}") from None


def run_grid(grid: Grid, out: Path, jobs: int = 2, ray: str | None = None, resume: bool = False,
             axes: Sequence[tuple[str, str]] = DEFAULT_AXES,
             on_result: Callable[[CaseResult], None] | None = None,
             on_start: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run the grid into out/ and write the maps; returns the envelope (envelope.json's content).
    resume: keep results.jsonl and skip the cases already in it (the grid must be the same: grid.json).
    Without resume a previous results.jsonl is renamed results.<time>.jsonl, not deleted. On Ctrl-C /
    SIGTERM the envelope of the finished cases is written (envelope.json/.md, 'interrupted'; the
    maps are drawn by the --resume that completes it), then KeyboardInterrupt propagates.
    on_start(n_todo, n_done) is called once the cases to run are known."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out)
    grid_file = out / "grid.json"
    meta = grid.to_json()
    if resume and grid_file.exists():
        old = json.loads(grid_file.read_text())
        if old.get("episode") != meta["episode"] or old.get("profile") != meta["profile"]:
            raise GridError(f"--resume: {grid_file} was written for another episode or profile; use a new --out")
    done = store.open(resume)  # resume: the complete records; else an old file set aside, not deleted
    previous = store.previous
    atomic_write_json(grid_file, meta, indent=1)
    cases = grid.cases()
    done_keys = {r["key"] for r in done}
    todo = [c for c in cases if c.key not in done_keys]
    if on_start:
        on_start(len(todo), len(cases) - len(todo))
    t0 = time.perf_counter()
    interrupted = False
    try:
        execute(todo, jobs=jobs, store=store, ray=ray, on_result=on_result)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        run_meta = {"n_cases": len(cases), "n_run_now": len(todo), "n_resumed": len(cases) - len(todo),
                    "jobs": jobs, "ray": ray, "wall_time_s": round(time.perf_counter() - t0, 1),
                    "interrupted": interrupted, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        if previous is not None:
            run_meta["previous_results"] = previous.name
        envelope = write_maps(store.read(), grid, out, axes, run_meta, maps=not interrupted)
    return envelope


# -- maps and the envelope --------------------------------------------------------------------------
def _dim_label(dim: str, v: Any) -> str:
    if dim in ("speed", "k_e") and float(v) == SCENARIO_VALUE:
        return "scenario's"
    if dim == "speed":
        return f"{float(v) * 1e3:g} mm/s"
    if dim == "k_e":
        return f"{float(v):g} N/m"
    if dim == "lag":
        return f"{int(v)} tick{'s' if int(v) != 1 else ''}"
    if dim == "sensor" and _as_sigma(str(v)) is not None:
        return f"σ {float(v):g} N"
    return Path(str(v)).stem if str(v).endswith((".yaml", ".yml")) else str(v)


def _label(controller: str) -> str:
    return controller.rpartition(":")[2] if ":" in controller else controller


def _failed(rec: dict[str, Any]) -> tuple[bool, str]:
    """(failed, cause) of a record (a record without a classification, e.g. a pool crash: an error)."""
    if "failed" not in rec:
        return True, "error"
    return bool(rec["failed"]), rec.get("cause") or ""


def envelope(records: Sequence[dict[str, Any]], grid: Grid) -> dict[str, Any]:
    """Per controller: runs, failures, rate and cause counts overall and per value of every dimension
    (the records of this grid only)."""
    keys = {c.key: c for c in grid.cases()}
    labels = [_label(c) for c in grid.controllers]
    env: dict[str, Any] = {}
    for lab in labels:
        env[lab] = {"all": _tally([]), "by": {d: {_dim_label(d, v): _tally([]) for v in vals}
                                             for d, vals in grid.dims().items()}}
    for rec in records:
        case = keys.get(rec.get("key"))
        if case is None:
            continue
        failed, cause = _failed(rec)
        slot = env[case.label]
        _add(slot["all"], failed, cause)
        for d in DIMENSIONS:
            _add(slot["by"][d][_dim_label(d, case.coord(d))], failed, cause)
    return env


def _tally(_: Any) -> dict[str, Any]:
    return {"n": 0, "failed": 0, "rate": None, "causes": {c: 0 for c in CAUSES}}


def _add(t: dict[str, Any], failed: bool, cause: str) -> None:
    t["n"] += 1
    if failed:
        t["failed"] += 1
        t["causes"][cause if cause in t["causes"] else "error"] += 1
    t["rate"] = t["failed"] / t["n"]


def envelope_markdown(env: dict[str, Any], grid: Grid, meta: dict[str, Any]) -> str:
    """The envelope as Markdown: failure rates per grid value side by side, then each controller's
    causes per value."""
    labs = list(env)
    n_done = sum(e["all"]["n"] for e in env.values())
    lines = ["# Robustness envelope", "",
             f"{n_done} of {grid.size} runs finished ({meta.get('wall_time_s')} s wall this session, "
             f"jobs={meta.get('jobs')}{', interrupted' if meta.get('interrupted') else ''}). Failure: "
             f"unstable, error, peak > 1.5 f_d, contact lost after first contact, true-force overshoot > "
             f"{OVERSHOOT_LIMIT_PCT:g} %, or no contact (docs/robustness.md). Rates aggregate over every "
             "other dimension and the seeds.", "",
             "## Failure rate per grid value", "",
             "| dimension | value | " + " | ".join(f"{lab} (n)" for lab in labs) + " |",
             "|---|---|" + "---|" * len(labs)]
    lines.append("| all | all | " + " | ".join(rate_cell(env[lab]["all"]) for lab in labs) + " |")
    for d, vals in grid.dims().items():
        for v in vals:
            vl = _dim_label(d, v)
            lines.append(f"| {d} | {vl} | " + " | ".join(rate_cell(env[lab]["by"][d][vl]) for lab in labs) + " |")
    for lab in labs:
        lines += ["", f"## {lab}: causes (first failure of each run)", "",
                  "| dimension | value | runs | failed | rate | " + " | ".join(CAUSES) + " |",
                  "|---|---|---|---|---|" + "---|" * len(CAUSES)]
        rows = [("all", "all", env[lab]["all"])] + [(d, _dim_label(d, v), env[lab]["by"][d][_dim_label(d, v)])
                                                    for d, vals in grid.dims().items() for v in vals]
        for d, vl, t in rows:
            rate = "n/a" if t["rate"] is None else f"{100 * t['rate']:.1f} %"
            lines.append(f"| {d} | {vl} | {t['n']} | {t['failed']} | {rate} | "
                         + " | ".join(str(t["causes"][c]) for c in CAUSES) + " |")
    return "\n".join(lines) + "\n"


def rate_cell(t: dict[str, Any]) -> str:
    return "n/a" if t["rate"] is None else f"{100 * t['rate']:.1f} % ({t['n']})"


def plot_map(records: Sequence[dict[str, Any]], grid: Grid, controller: str, x: str, y: str,
             path: Path) -> Path:
    """A failure-rate heatmap of one controller over dimensions x and y (aggregated over the others
    and the seeds), each cell annotated with its rate and failed/runs; PNG with the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = {c.key: c for c in grid.cases() if c.label == _label(controller)}
    xs, ys = list(grid.dims()[x]), list(grid.dims()[y])
    xl, yl = [_dim_label(x, v) for v in xs], [_dim_label(y, v) for v in ys]
    n = np.zeros((len(ys), len(xs)))
    f = np.zeros_like(n)
    for rec in records:
        case = keys.get(rec.get("key"))
        if case is None:
            continue
        i, j = yl.index(_dim_label(y, case.coord(y))), xl.index(_dim_label(x, case.coord(x)))
        n[i, j] += 1
        f[i, j] += _failed(rec)[0]
    rate = np.where(n > 0, f / np.maximum(n, 1), np.nan)
    fig, ax = plt.subplots(figsize=(1.6 * len(xs) + 2.6, 0.8 * len(ys) + 1.8))
    im = ax.imshow(rate, cmap="RdYlGn_r", vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(len(ys)):
        for j in range(len(xs)):
            txt = "no runs" if n[i, j] == 0 else f"{100 * rate[i, j]:.0f} %\n{int(f[i, j])}/{int(n[i, j])}"
            ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                    color="white" if n[i, j] and (rate[i, j] > 0.75 or rate[i, j] < 0.2) else "black")
    ax.set_xticks(range(len(xs)), xl, rotation=20, ha="right", fontsize=8)
    ax.set_yticks(range(len(ys)), yl, fontsize=8)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{_label(controller)}: failure rate ({int(f.sum())}/{int(n.sum())} runs)", fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="failure rate")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


def map_path(out: Path, controller: str, x: str, y: str) -> Path:
    """File of one controller's map over x (columns) and y (rows)."""
    safe = re.sub(r"[^A-Za-z0-9_-]+", "_", _label(controller))
    return Path(out) / f"failure-{safe}-{y}-by-{x}.png"


def write_maps(records: Sequence[dict[str, Any]], grid: Grid, out: Path,
               axes: Sequence[tuple[str, str]] = DEFAULT_AXES, meta: dict[str, Any] | None = None,
               maps: bool = True) -> dict[str, Any]:
    """envelope.json, envelope.md and (maps) every controller's maps in out/ from the records so far."""
    meta = meta or {}
    env = envelope(records, grid)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "envelope.json", {"meta": meta, "grid": grid.to_json(), "envelope": env}, indent=1)
    atomic_write_text(out / "envelope.md", envelope_markdown(env, grid, meta))
    for c in (grid.controllers if maps else ()):
        for x, y in axes:
            plot_map(records, grid, c, x, y, map_path(out, c, x, y))
    return env




# -- the --axes option -------------------------------------------------------------------------------
def parse_axes(items: Sequence[str] | None) -> list[tuple[str, str]]:
    """--axes values 'X,Y' (columns X, rows Y) as pairs; GridError for a malformed one."""
    if not items:
        return list(DEFAULT_AXES)
    out = []
    for it in items:
        parts = [p.strip() for p in it.split(",")]
        if len(parts) != 2 or not all(parts):
            raise GridError(f"--axes takes two grid dimensions as X,Y (e.g. lag,sensor), got {it!r}")
        out.append((parts[0], parts[1]))
    return out


__all__ = ["CAUSES", "DIMENSIONS", "Episode", "FailureWatch", "Grid", "GridError", "RobustCase", "RobustResult",
           "build_robust_scenario", "check_grid", "classify", "parse_axes", "rate_cell", "read_records", "run_grid",
           "write_maps"]
