"""The control loop: backend -> estimator -> controller -> IK -> backend, one tick at a time.

It does not know which backend it drives. The trace is preallocated and kept whatever happens:
an unstable run (NaN, force over the safety limit) stops with `status = 'unstable'` and a reason.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numba import njit

from cfpc_mj.api import (
    PHASES,
    Command,
    ContactDetector,
    ControlContext,
    ControllerError,
    ForceModeSpec,
    Observation,
    ToolInfo,
    controller_channels,
)
from cfpc_mj.backends.base import Backend, BackendError, PhysicsUnstable, ProtectiveStop, Reading
from cfpc_mj.backends.sim import SimBackend, nominal_surface
from cfpc_mj.controllers.force_position import ForcePositionController, ForcePositionParams
from cfpc_mj.errors import EXIT_RUN_FAILED, CfpcError
from cfpc_mj.loop.faults import describe, traceback_text
from cfpc_mj.loop.trace import COLUMNS, Trace
from cfpc_mj.robot.estimator import KalmanParams, ToolParams, WrenchEstimator, WrenchKalman, tool_params_for
from cfpc_mj.robot.kinematics import Kinematics, kinematics_for
from cfpc_mj.scene import model as scene_model
from cfpc_mj.scene.path import ForceProfile, PathPlanner, tool_rotation
from cfpc_mj.scene.scenario import Scenario

#: Held still at the start pose before t = 0 (s): the first ZERO_SETTLE_S to settle, then the sensor
#: is zeroed on the mean of the rest (ZERO_HOLD_S - ZERO_SETTLE_S). The averaging window sets the
#: zeroing error: sigma / sqrt(samples) (0.35 N for a 3.5 N sensor over 25 samples, 0.18 N over 200).
ZERO_HOLD_S = 0.5
ZERO_SETTLE_S = 0.1
#: The loop's own contact detector (for controllers that do not report contact): the filtered force
#: above ControlContext.contact_threshold for this long (s).
DETECTOR_HOLD_S = 0.01


class Observer(Protocol):
    """Receives the trace as it fills (e.g. the Rerun recorder)."""

    def on_start(self, trace: Trace) -> None: ...
    def on_ticks(self, trace: Trace, start: int, stop: int) -> None: ...
    def on_end(self, trace: Trace) -> None: ...


@dataclass
class RunResult:
    """trace: what was recorded; status: 'ok' | 'unstable' | 'failed' | 'stopped' (the caller's
    `stop_when` ended it); reason: why it stopped early."""

    trace: Trace
    status: str = "ok"
    reason: str = ""
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)


class ControllerFault(CfpcError, RuntimeError):
    """The controller raised or returned something unusable; the run stops, the trace is kept."""
    exit_code = EXIT_RUN_FAILED


def kalman_for(scn: Scenario) -> KalmanParams:
    """Filter noise figures from the scenario's effective sensor noise (profile and overrides resolved;
    floored so a noiseless run still filters)."""
    noise_force, noise_torque = scn.sensor.noise_std()
    return KalmanParams(meas_std_force=max(noise_force, 0.05), meas_std_torque=max(noise_torque, 0.002))


#: Contact threshold in standard deviations of the force error a free-space reading can have after
#: filtering (filtered noise, zeroing error and bias drift together; one-sided 5 sigma), never below 1 N.
CONTACT_SIGMAS = 5.0
CONTACT_MIN_N = 1.0


def zero_ticks(dt: float) -> tuple[int, int]:
    """(ticks held still before t = 0, ticks of it discarded before averaging) at control period dt."""
    return max(2, int(round(ZERO_HOLD_S / dt))), max(1, int(round(ZERO_SETTLE_S / dt)))


def _correlated_ticks(scn: Scenario) -> float:
    """How many control ticks one independent noise sample of the sensor lasts: 1 for a white sensor
    read every tick; rate / sample_rate for one that holds its samples; about rate / (2 f_c) behind a
    first-order low-pass of bandwidth f_c."""
    sc, rate = scn.sensor, scn.timing.control_rate
    indep = rate
    if 0.0 < sc.sample_rate_hz < indep:
        indep = sc.sample_rate_hz
    if sc.bandwidth_hz > 0.0:
        indep = min(indep, 2.0 * sc.bandwidth_hz)
    return max(1.0, rate / indep)


def filtered_noise_std(scn: Scenario, kalman: KalmanParams | None = None) -> float:
    """Std (N) of the Kalman-filtered force noise along the tool axis for this scenario's sensor.
    The filter is much slower than the sensor, so noise that stays correlated over k ticks (held
    samples, a low-pass) passes with about sqrt(k) times the white-noise std (the false-trigger
    benchmark found a Robotiq FT 300, 100 Hz held at 500 Hz, over a white-noise threshold 400 times an
    hour)."""
    white = WrenchKalman(kalman or kalman_for(scn), 1.0 / scn.timing.control_rate).output_noise_std(2)
    return white * math.sqrt(_correlated_ticks(scn))


def zeroing_error_std(scn: Scenario) -> float:
    """Std (N) of the bias left after zeroing: the sensor's noise over the independent samples in
    the averaging window (a sensor slower than the control rate, or low-passed, gives fewer)."""
    rate = scn.timing.control_rate
    n_hold, n_settle = zero_ticks(1.0 / rate)
    independent = (n_hold - n_settle) / _correlated_ticks(scn)
    return scn.sensor.noise_std()[0] / math.sqrt(max(1.0, independent))


def drift_std(scn: Scenario) -> float:
    """Std (N) the bias can drift over the whole run (random walk, N/sqrt(s), times sqrt(duration))."""
    return scn.sensor.bias_drift_force * math.sqrt(scn.timing.duration)


def contact_noise_std(scn: Scenario, kalman: KalmanParams | None = None) -> float:
    """Std (N) of the filtered force a contact detector sees in free space: filtered noise, zeroing
    error and drift added in quadrature."""
    return math.sqrt(filtered_noise_std(scn, kalman) ** 2 + zeroing_error_std(scn) ** 2 + drift_std(scn) ** 2)


def contact_threshold(scn: Scenario, kalman: KalmanParams | None = None) -> float:
    """A contact threshold (N) above what free space can read: max(1 N, 5 sigma of contact_noise_std)."""
    return max(CONTACT_MIN_N, CONTACT_SIGMAS * contact_noise_std(scn, kalman))


def context_for(scn: Scenario, profile: str, dt: float, tool: ToolParams = ToolParams(),
                kalman: KalmanParams | None = None, backend: str = "") -> ControlContext:
    """The ControlContext of a run of `scn` with force profile `profile` at control period dt (s)."""
    prof = scn.profiles[profile]
    f_max = max(f for _, f in prof.knots) + (prof.sine.amplitude if prof.sine else 0.0)
    return ControlContext(
        dt=dt, surface=nominal_surface(scn), k_e_nominal=scn.surface.k_e * scn.surface.k_e_nominal_factor,
        force_limit=scn.safety.force_limit, contact_threshold=contact_threshold(scn, kalman),
        noise_std=contact_noise_std(scn, kalman), f_desired_max=f_max,
        tool=ToolInfo(tool.mass, tuple(tool.com), 0.05), scenario=scn, backend=backend)


def default_controller(scn: Scenario, name: str) -> ForcePositionParams:
    """The parameters of the built-in preset `name` (kept for callers of the old API; the
    scenario-dependent parts, nominal stiffness, rate scaling of beta and the contact threshold, come
    from the ControlContext at reset)."""
    from cfpc_mj.controllers.force_position import preset

    del scn
    return preset(name)


def make_controller(ctrl: object) -> tuple[object, str, dict]:
    """(controller instance, its name, its parameters as a dict) from a controller object, a
    ControllerSpec, a spec string or ForcePositionParams."""
    from cfpc_mj.controllers.registry import ControllerSpec, check_controller, resolve

    if isinstance(ctrl, str):
        ctrl = resolve(ctrl)
    if isinstance(ctrl, ControllerSpec):
        params = ctrl.params()
        return ctrl.build(), ctrl.name, _params_dict(params)
    if isinstance(ctrl, ForcePositionParams):
        return ForcePositionController(ctrl), _preset_name(ctrl), ctrl.to_dict()
    check_controller(ctrl, type(ctrl).__name__)
    return ctrl, type(ctrl).__name__, _params_dict(getattr(ctrl, "params", getattr(ctrl, "p", None)))


def _params_dict(params: object) -> dict:
    import dataclasses

    return dataclasses.asdict(params) if dataclasses.is_dataclass(params) else {}


def _preset_name(p: ForcePositionParams) -> str:
    from cfpc_mj.controllers.force_position import PRESET_PARAMS, ablation_name

    for name, q in PRESET_PARAMS.items():
        if q == p:
            return name
    return ablation_name(p)


class ControlLoop:
    """One run's pipeline, stage by stage (each stage a method, so benchmarks can time them):

        sense -> estimate -> decide -> solve_ik -> record -> actuate        (= `tick`)

    `decide` builds the Observation, calls the controller (any object of the cfpc_mj.api protocol)
    and checks its Command. Frames and units: see trace.py and api.py. The state of the tick in
    progress lives in attributes named after what they hold; nothing is global.
    """

    def __init__(self, scn: Scenario, ctrl: object, profile: str, backend: Backend,
                 kalman: KalmanParams, tool: ToolParams, kinematics: Kinematics) -> None:
        self.scn = scn
        self.backend = backend
        self.kin = kinematics
        self.dt = backend.control_dt
        self.nominal = nominal_surface(scn)
        self.planner = PathPlanner(scn.path)
        self.f_d_of = ForceProfile(scn.profiles[profile])
        self.est = WrenchEstimator(kalman, self.dt, tool)
        self.ctrl, self.ctrl_name, ctrl_params = make_controller(ctrl)
        self.ctx = context_for(scn, profile, self.dt, tool, kalman, type(backend).__name__)
        extra = controller_channels(self.ctrl)
        self.n_ticks = int(round(scn.timing.duration / self.dt))
        self.trace = Trace(capacity=self.n_ticks, extra=extra)
        # scalar channels as one column index (an item write costs a quarter of a slice write), vectors as slices
        self._extra_cols = [(name, a if b == a + 1 and extra[name] == () else slice(a, b))
                            for name in extra for a, b in (self.trace.columns[name],)]
        self.trace.meta = {
            "scenario": scn.model_dump(mode="json"), "profile": profile,
            "controller": {"name": self.ctrl_name, **ctrl_params},
            "controller_channels": {k: list(v) for k, v in extra.items()},
            "kalman": kalman.__dict__, "tool": tool.__dict__, "control_dt": self.dt,
            "backend": type(backend).__name__,
        }
        s0, self.h0 = self.planner.update(0.0, False)
        p0 = self.nominal.point(s0) + self.h0 * self.nominal.normal(s0)
        self.q_start = kinematics.solve_ik(np.array(scene_model.HOME_Q), p0, tool_rotation(self.nominal, s0))
        self.q_cmd = self.q_start.copy()
        self.t_start = 0.0
        self.contact = False
        self.force_stop = False  #: the loop's own force check stopped the run
        self.detector = ContactDetector(self.ctx.contact_threshold, int(round(DETECTOR_HOLD_S / self.dt)))
        self._s_frame = float("nan")  # path coordinate of the surface frame held in base, n, R_cmd
        self.fm_spec: ForceModeSpec | None = None  #: this tick's force-mode request (None: position control)
        self.fm_on = False  #: the robot is in force mode

    def start(self) -> Reading:
        """Bring the arm to the start pose, hold still and zero the sensor there (ZERO_HOLD_S)."""
        reading = self.backend.reset(self.q_start)
        zero = []
        n_hold, n_settle = zero_ticks(self.dt)
        for _ in range(n_hold):
            self.backend.command(self.q_cmd)
            self.backend.step()
            reading = self.backend.read()
            zero.append(reading.wrench)
        self.est.zero(np.array(zero[n_settle:]), self.kin.sensor_rotation(reading.q))
        zero_robot = getattr(self.backend, "zero_ft_sensor", None)
        if zero_robot is not None:  # the robot's own TCP wrench (force mode) zeroed where ours is
            zero_robot()
        try:
            self.ctrl.reset(self.ctx)
        except Exception as exc:  # noqa: BLE001 - a user's controller failing is reported, not a traceback
            raise ControllerFault(f"controller {self.ctrl_name!r} raised in reset(): {describe(exc)}") from exc
        self.t_start = reading.t
        return reading

    # -- the stages of one tick --------------------------------------------------------------------
    def sense(self) -> None:
        self.reading = self.backend.read()
        self.t = self.reading.t - self.t_start
        self.p, self.R, self.v = self.kin.tcp_pose_vel(self.reading.q, self.reading.qd)

    def estimate(self) -> str:
        """Compensate and filter the wrench; returns a stop reason ('' to go on)."""
        # the sensor frame is the tcp frame rotated by nothing (same body, identity site rotations)
        self.raw, self.filt = self.est.step(self.reading.wrench, self.R)
        # one float check for both (NaN and inf propagate through the sum; ~10x cheaper than np.isfinite)
        if not math.isfinite(sum(self.raw.tolist()) + sum(self.reading.q.tolist())):
            return f"non-finite state at t = {self.t:.3f} s"
        self.f_meas = -float(self.filt[2])  # the surface pushes the tool along -z_tool: compressive > 0
        self.wrench_world = _rotate_wrench(self.R, self.filt)
        return ""

    def decide(self) -> str:
        """Reference, desired force, the controller's Command; returns a stop reason ('' to go on).
        = `observe`, the controller's `step`, then `apply`."""
        obs = self.observe()
        try:
            cmd = self.ctrl.step(obs)
        except Exception as exc:  # noqa: BLE001 - any error in a controller stops the run, trace kept
            raise ControllerFault(f"controller {self.ctrl_name!r} raised at t = {self.t:.3f} s: "
                                  f"{describe(exc)}") from exc
        return self.apply(cmd)

    def observe(self) -> Observation:
        """The first half of `decide`: this tick's reference, desired force and Observation (also kept
        in `self.obs`). A caller that supplies commands itself (cfpc_mj.gym.env) calls `observe`, then
        `apply` with its own Command, instead of `decide`."""
        self.s_path, self.h_ref = self.planner.update(self.t, self.contact)
        self.f_d = self.f_d_of(self.t - self.planner.t_contact)
        if self.s_path != self._s_frame:  # s moves only in the traverse: until then the frame is the same
            self._s_frame = self.s_path
            # nominal surface point and normal (world) as floats: 3-vector numpy costs more than the math
            self.base = self.nominal.point_xyz(self.s_path)
            self.n = self.nominal.normal_xyz(self.s_path)
            self.R_cmd = tool_rotation(self.nominal, self.s_path)
        (bx, by, bz), (nx, ny, nz), h = self.base, self.n, self.h_ref
        self.ref_pos = np.array([bx + h * nx, by + h * ny, bz + h * nz])
        self.phase = self.planner.phase(self.t)
        r = self.reading
        obs = Observation(self.t, self.dt, self.f_meas, self.f_d, self.filt, self.wrench_world, self.p, self.R,
                          self.v, self.ref_pos, self.R_cmd, self.base, self.n, h, self.s_path, PHASES[self.phase],
                          r.q, r.qd)
        self.obs = obs
        return obs

    def apply(self, cmd: object) -> str:
        """The second half of `decide`: check this tick's Command (pos, rot; world) and take its contact
        decision (None: the loop's detector); returns a stop reason ('' to go on)."""
        if type(cmd) is not Command:
            cmd = _as_command(cmd, self.ctrl_name)
        self.cmd = cmd
        self.p_cmd, self.R_target = cmd.pos, cmd.rot
        try:
            finite = math.isfinite(sum(self.p_cmd.tolist()) + sum(self.R_target.ravel().tolist()))
        except (AttributeError, TypeError):
            raise ControllerFault(f"controller {self.ctrl_name!r} returned a Command whose pos/rot are not "
                                  "numpy arrays (3,) and (3, 3)") from None
        if not finite or self.p_cmd.shape != (3,) or self.R_target.shape != (3, 3):
            return (f"controller {self.ctrl_name!r} returned a non-finite or malformed command at "
                    f"t = {self.t:.3f} s (pos {self.p_cmd!r})")
        self.contact = cmd.contact if cmd.contact is not None else self.detector(self.f_meas)
        self.fm_spec = cmd.force_mode_spec
        if self.fm_spec is not None:
            return self._check_force_mode(self.fm_spec)
        return ""

    def _check_force_mode(self, spec: object) -> str:
        """A Command's force-mode request, checked before it reaches the robot; a stop reason or ''."""
        if not isinstance(spec, ForceModeSpec):
            raise ControllerFault(f"controller {self.ctrl_name!r} returned a force_mode_spec that is a "
                                  f"{type(spec).__name__}, not a cfpc_mj.ForceModeSpec (use Command.force_mode)")
        problems = spec.validate(self.scn.safety.force_limit)
        if problems:
            return (f"controller {self.ctrl_name!r} asked for an invalid force mode at t = {self.t:.3f} s "
                    f"(not sent): " + "; ".join(problems))
        if not hasattr(self.backend, "force_mode"):
            return f"the {type(self.backend).__name__} backend has no force mode (controller {self.ctrl_name!r})"
        return ""

    def solve_ik(self) -> None:
        self.q_cmd = self.kin.ik_step(self.q_cmd, self.p_cmd, self.R_target)

    def record(self) -> str:
        """Write the tick into the trace; returns a stop reason if the force is over the safety limit."""
        i = self.trace.row()
        row = self.trace.buf[i]
        f_norm = _fill_row(row, self.t, self.raw, self.filt, self.wrench_world, self.est.kalman.innovation,
                           self.f_meas, self.reading.f_true, self.f_d, self.s_path, self.p, self.R, self.ref_pos,
                           self.p_cmd, self.reading.q, self.q_cmd, float(self.contact), float(self.phase))
        if self.cmd.values:
            self.write_channels(row, self.cmd.values)
        if f_norm > self.scn.safety.force_limit:
            self.force_stop = True
            return (f"contact force {f_norm:.1f} N over the safety limit "
                    f"{self.scn.safety.force_limit:.0f} N at t = {self.t:.3f} s")
        return ""

    def write_channels(self, row: np.ndarray, values: Mapping[str, Any]) -> None:
        """Write a Command's values of the controller's declared channels into a trace row (missing
        names stay NaN)."""
        for name, col in self._extra_cols:
            v = values.get(name)
            if v is not None:
                row[col] = v

    def finish_meta(self, status: str, reason: str) -> None:
        """Write the run's phases, the backend's events, status and reason into the trace's meta (at the
        end of a run, before metrics are computed)."""
        meta = self.trace.meta
        meta.update(self.planner.phases())
        meta["backend_events"] = list(getattr(self.backend, "events", []))
        timing = getattr(self.backend, "timing_stats", None)  # RTDE: late ticks, longest robot silence
        if timing:
            meta["backend_timing"] = dict(timing)
        meta["status"] = status
        meta["reason"] = reason

    def actuate(self) -> None:
        try:
            if self.fm_spec is not None:  # force mode first: the joint command is then the motion under it
                self.backend.force_mode(self.fm_spec)
                self.fm_on = True
            elif self.fm_on:
                self.backend.end_force_mode()
                self.fm_on = False
            self.backend.command(self.q_cmd)
        except BackendError as exc:  # say how far the controller asked to go: the IK step limit hides it
            gap = math.dist(self.p_cmd.tolist(), self.p.tolist())
            # in force mode the motion is meant to be far from the TCP on the compliant axes: no note there
            if gap > 0.01 and self.fm_spec is None and not self.fm_on:
                raise type(exc)(f"{exc} (the controller's TCP target was {gap:.3f} m from the TCP)") from None
            raise
        self.backend.step()

    def tick(self) -> str:
        """One control tick; returns '' or the reason the run must stop (it is then unstable)."""
        self.sense()
        reason = self.estimate() or self.decide()
        if reason:
            return reason
        self.solve_ik()
        reason = self.record()
        if reason:
            return reason
        self.actuate()
        return ""


def _as_command(cmd: object, name: str) -> Command:
    """A controller's return value as a Command (a (pos, rot[, contact, values]) tuple is accepted)."""
    if isinstance(cmd, tuple) and 2 <= len(cmd) <= 4:
        try:
            return Command(*(np.asarray(c, dtype=float) if i < 2 else c for i, c in enumerate(cmd)))
        except (TypeError, ValueError):
            pass
    raise ControllerFault(f"controller {name!r} returned {type(cmd).__name__}, not a cfpc_mj.Command")


def run(
    scn: Scenario,
    ctrl: object,
    profile: str | None = None,
    *,
    backend: Backend | None = None,
    kalman: KalmanParams | None = None,
    tool: ToolParams | None = None,
    observers: Sequence[Observer] = (),
    observe_every: int = 50,
    progress: Callable[[float], None] | None = None,
    kinematics: Kinematics | None = None,
    stop_when: Callable[[Trace, int], str] | None = None,
    stop_every: int = 25,
) -> RunResult:
    """Run one scenario with one controller (a controller object, a ControllerSpec, a spec string
    such as 'cfpc' or 'my_ctrl.py:Admittance', or ForcePositionParams). profile: 'constant' |
    'variable' (default: the scenario's). Raises ControllerError for a controller that cannot be
    built; a controller failing during the run ends it with status 'failed', the trace kept.

    stop_when(trace, n) -> str: an optional early stop, called every `stop_every` ticks (after the
    tick's row is recorded; n = rows filled); a non-empty return ends the run there with status
    'stopped' and that reason (trace.meta['stopped_early']), the trace kept. Without it the loop is
    exactly the same as before (no call, no check)."""
    profile = profile or scn.default_profile
    if stop_every < 1:
        raise ValueError(f"stop_every must be >= 1 tick, got {stop_every}")
    if profile not in scn.profiles:
        raise ValueError(f"scenario {scn.name!r} has no profile {profile!r}; it has: {', '.join(scn.profiles)}")
    backend = backend or SimBackend(scn)
    try:
        loop = ControlLoop(scn, ctrl, profile, backend, kalman or kalman_for(scn),
                           tool or tool_params_for(scn.grinder.tool_mass, scn.grinder.tool_com),
                           kinematics or kinematics_for(scn))
    except BaseException:
        backend.close()
        raise
    trace = loop.trace
    result = RunResult(trace)
    t0_wall = time.perf_counter()
    last_obs = 0
    for ob in observers:
        ob.on_start(trace)
    try:
        loop.start()
        for _ in range(loop.n_ticks):
            reason = loop.tick()
            if reason:
                result.status, result.reason = "unstable", reason
                # the loop's own checks (non-finite command, force over the limit) stop a real arm the
                # way the backend's do (RTDE: retract after a force stop, then servoStop)
                safety_stop = getattr(backend, "safety_stop", None)
                if safety_stop is not None:
                    safety_stop(reason, retract=loop.force_stop)
                break
            if stop_when is not None and trace.n % stop_every == 0:
                reason = stop_when(trace, trace.n)
                if reason:
                    result.status, result.reason = "stopped", reason
                    trace.meta["stopped_early"] = reason
                    break
            if trace.n - last_obs >= observe_every:
                for ob in observers:
                    ob.on_ticks(trace, last_obs, trace.n)
                last_obs = trace.n
                if progress:
                    progress(trace.n / loop.n_ticks)
    except ProtectiveStop as exc:
        result.status, result.reason = "protective-stop", str(exc)
    except PhysicsUnstable as exc:
        result.status, result.reason = "unstable", str(exc)
    except (BackendError, ControllerFault) as exc:
        result.status, result.reason = "failed", str(exc)
        if isinstance(exc, ControllerFault) and exc.__cause__ is not None:  # the controller's own error
            trace.meta["traceback"] = traceback_text(exc.__cause__)
    except KeyboardInterrupt:
        result.status, result.reason = "failed", "interrupted (Ctrl-C)"
    finally:
        backend.close()
        if trace.n > last_obs:
            for ob in observers:
                ob.on_ticks(trace, last_obs, trace.n)
        loop.finish_meta(result.status, result.reason)
        for ob in observers:
            ob.on_end(trace)
    result.wall_time = time.perf_counter() - t0_wall
    if progress:
        progress(1.0)
    return result


__all__ = ["ControlLoop", "ControllerError", "ControllerFault", "RunResult", "run", "context_for"]


# Explicit signatures (any layout): compiled at import, never in the middle of a real-time loop.
@njit("float64[:](float64[:, :])", cache=True)
def mat2quat(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix, MuJoCo's mju_mat2Quat (the largest component first, then
    normalised) compiled so that the trace row is written in one call (tested against MuJoCo's)."""
    q = np.empty(4)
    if R[0, 0] + R[1, 1] + R[2, 2] > 0.0:
        q[0] = 0.5 * math.sqrt(1.0 + R[0, 0] + R[1, 1] + R[2, 2])
        q[1] = 0.25 * (R[2, 1] - R[1, 2]) / q[0]
        q[2] = 0.25 * (R[0, 2] - R[2, 0]) / q[0]
        q[3] = 0.25 * (R[1, 0] - R[0, 1]) / q[0]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        q[1] = 0.5 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0] = 0.25 * (R[2, 1] - R[1, 2]) / q[1]
        q[2] = 0.25 * (R[0, 1] + R[1, 0]) / q[1]
        q[3] = 0.25 * (R[0, 2] + R[2, 0]) / q[1]
    elif R[1, 1] > R[2, 2]:
        q[2] = 0.5 * math.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q[0] = 0.25 * (R[0, 2] - R[2, 0]) / q[2]
        q[1] = 0.25 * (R[0, 1] + R[1, 0]) / q[2]
        q[3] = 0.25 * (R[1, 2] + R[2, 1]) / q[2]
    else:
        q[3] = 0.5 * math.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q[0] = 0.25 * (R[1, 0] - R[0, 1]) / q[3]
        q[1] = 0.25 * (R[0, 2] + R[2, 0]) / q[3]
        q[2] = 0.25 * (R[1, 2] + R[2, 1]) / q[3]
    return q / math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)


@njit("float64[:](float64[:, :], float64[:])", cache=True)
def _rotate_wrench(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    """[R f; R tau] of a sensor-frame wrench w (6), R: world <- sensor."""
    out = np.empty(6)
    for i in range(3):
        out[i] = R[i, 0] * w[0] + R[i, 1] * w[1] + R[i, 2] * w[2]
        out[3 + i] = R[i, 0] * w[3] + R[i, 1] * w[4] + R[i, 2] * w[5]
    return out


#: Column starts of the core channels, in the order _fill_row writes them (trace.CHANNELS order).
_C = {name: a for name, (a, _) in COLUMNS.items()}


@njit("float64(float64[:], float64, float64[:], float64[:], float64[:], float64[:], float64, float64, float64, "
      "float64, float64[:], float64[:, :], float64[:], float64[:], float64[:], float64[:], float64, float64)",
      cache=True)
def _fill_row(row: np.ndarray, t: float, raw: np.ndarray, filt: np.ndarray, wrench_world: np.ndarray,
              innovation: np.ndarray, f_meas: float, f_true: float, f_des: float, s_path: float, p: np.ndarray,
              R: np.ndarray, ref_pos: np.ndarray, p_cmd: np.ndarray, q: np.ndarray, q_cmd: np.ndarray,
              contact: float, phase: float) -> float:
    """The core channels of one trace row, in trace.CHANNELS order (compiled: one call instead of ~20
    numpy ones; tests/test_fast_paths.py checks the layout against trace.COLUMNS). R: world <- tcp.
    Returns the norm of the compensated force (N) for the safety check."""
    row[0] = t
    row[1:7] = raw
    row[7:13] = filt
    row[13:19] = wrench_world
    row[19:25] = innovation
    row[25] = f_meas
    row[26] = f_true
    row[27] = f_des
    row[28] = s_path
    row[29:32] = p
    row[32:36] = mat2quat(R)
    row[36:39] = ref_pos
    row[39:42] = p_cmd
    row[42:48] = q
    row[48:54] = q_cmd
    row[54] = contact
    row[55] = phase
    return math.sqrt(raw[0] ** 2 + raw[1] ** 2 + raw[2] ** 2)


#: The layout _fill_row writes, checked at import against trace.COLUMNS (a changed CHANNELS fails here).
_FILL_ROW_LAYOUT = {"t": 0, "wrench_raw": 1, "wrench_filt": 7, "wrench_world": 13, "innovation": 19, "f_meas": 25,
                    "f_true": 26, "f_des": 27, "s_path": 28, "tcp_pos": 29, "tcp_quat": 32, "ref_pos": 36,
                    "cmd_pos": 39, "q": 42, "q_cmd": 48, "contact": 54, "phase": 55}
if _FILL_ROW_LAYOUT != _C:
    raise ImportError(f"runner._fill_row's layout {_FILL_ROW_LAYOUT} differs from trace.COLUMNS {_C}")
