"""The control loop: backend -> estimator -> controller -> IK -> backend, one tick at a time.

It does not know which backend it drives. The trace is preallocated and kept whatever happens:
an unstable run (NaN, force over the safety limit) stops with `status = 'unstable'` and a reason.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from . import model as scene_model
from .backends.base import Backend, BackendError
from .backends.sim import SimBackend, nominal_surface
from .controller import ControllerParams, ForcePositionController, preset
from .estimator import KalmanParams, ToolParams, WrenchEstimator
from .kinematics import Kinematics
from .path import ForceProfile, PathPlanner, tool_rotation
from .scenario import Scenario
from .trace import Trace

ZERO_TICKS = 50  #: ticks held at the start pose to zero the sensor before t = 0


class Observer(Protocol):
    """Receives the trace as it fills (e.g. the Rerun recorder)."""

    def on_start(self, trace: Trace) -> None: ...
    def on_ticks(self, trace: Trace, start: int, stop: int) -> None: ...
    def on_end(self, trace: Trace) -> None: ...


@dataclass
class RunResult:
    """trace: what was recorded; status: 'ok' | 'unstable' | 'failed'; reason: why it stopped early."""

    trace: Trace
    status: str = "ok"
    reason: str = ""
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)


def kalman_for(scn: Scenario) -> KalmanParams:
    """Filter noise figures from the scenario's sensor model (floored so a noiseless run still filters)."""
    return KalmanParams(meas_std_force=max(scn.sensor.noise_force, 0.05),
                        meas_std_torque=max(scn.sensor.noise_torque, 0.002))


def default_controller(scn: Scenario, name: str) -> ControllerParams:
    k_nom = scn.surface.k_e * scn.surface.k_e_nominal_factor
    return preset(name, control_rate=scn.timing.control_rate, k_e_nominal=k_nom)


def run(
    scn: Scenario,
    ctrl: ControllerParams,
    profile: str | None = None,
    *,
    backend: Backend | None = None,
    kalman: KalmanParams | None = None,
    tool: ToolParams = ToolParams(),
    observers: Sequence[Observer] = (),
    observe_every: int = 50,
    progress: Callable[[float], None] | None = None,
    kinematics: Kinematics | None = None,
) -> RunResult:
    """Run one scenario with one controller. profile: 'constant' | 'variable' (default: scenario's)."""
    profile = profile or scn.default_profile
    if profile not in scn.profiles:
        raise ValueError(f"scenario {scn.name!r} has no profile {profile!r}; it has: {', '.join(scn.profiles)}")
    backend = backend or SimBackend(scn)
    dt = backend.control_dt
    kin = kinematics or Kinematics()
    nominal = nominal_surface(scn)
    planner = PathPlanner(scn.path)
    f_d_of = ForceProfile(scn.profiles[profile])
    kalman = kalman or kalman_for(scn)
    est = WrenchEstimator(kalman, dt, tool)
    ctl = ForcePositionController(ctrl, dt)

    n_ticks = int(round(scn.timing.duration / dt))
    trace = Trace(capacity=n_ticks)
    trace.meta = {
        "scenario": scn.model_dump(mode="json"), "profile": profile, "controller": ctrl.to_dict(),
        "kalman": kalman.__dict__, "tool": tool.__dict__, "control_dt": dt, "backend": type(backend).__name__,
    }
    result = RunResult(trace)
    t0_wall = time.perf_counter()

    s0, h0 = planner.update(0.0, False)
    R0 = tool_rotation(nominal, s0)
    q_cmd = kin.solve_ik(np.array(scene_model.HOME_Q), nominal.point(s0) + h0 * nominal.normal(s0), R0)
    reading = backend.reset(q_cmd)
    last_obs = 0
    for ob in observers:
        ob.on_start(trace)
    try:
        zero = []
        for _ in range(ZERO_TICKS):  # hold still and zero the sensor at the start pose
            backend.command(q_cmd)
            backend.step()
            reading = backend.read()
            zero.append(reading.wrench)
        est.zero(np.array(zero[ZERO_TICKS // 2:]), kin.sensor_rotation(reading.q))
        ctl.reset(h0)
        t_start = reading.t
        for _ in range(n_ticks):
            reading = backend.read()
            t = reading.t - t_start
            p, R = kin.tcp_pose(reading.q)
            raw, filt = est.step(reading.wrench, R)  # sensor frame == tcp frame (same body, no rotation)
            if not (np.all(np.isfinite(raw)) and np.all(np.isfinite(reading.q))):
                result.status, result.reason = "unstable", f"non-finite state at t = {t:.3f} s"
                break
            f_norm = float(np.linalg.norm(raw[:3]))
            f_meas = -float(filt[2])  # the surface pushes the tool along -z_tool: compressive > 0
            s_path, h_ref = planner.update(t, ctl.contact)
            f_d = f_d_of(t - planner.t_contact)
            out = ctl.step(f_meas, f_d, h_ref)
            n = nominal.normal(s_path)
            base = nominal.point(s_path)
            p_cmd = base + out.h_cmd * n
            R_cmd = tool_rotation(nominal, s_path)
            q_cmd = kin.ik_step(q_cmd, p_cmd, R_cmd)

            i = trace.row()
            d = trace.data
            d["t"][i] = t
            d["wrench_raw"][i] = raw
            d["wrench_filt"][i] = filt
            d["wrench_world"][i, :3] = R @ filt[:3]
            d["wrench_world"][i, 3:] = R @ filt[3:]
            d["innovation"][i] = est.kalman.innovation
            d["f_meas"][i] = f_meas
            d["f_true"][i] = reading.f_true
            d["f_des"][i] = f_d
            d["s_w"][i] = (1.0, 1.0, out.s, 1.0, 1.0, 1.0)
            d["s_bin"][i] = out.s_bin
            d["q_b"][i] = out.q_b
            d["q_k"][i] = out.q_k
            d["h_pos"][i] = out.h_pos
            d["h_force"][i] = out.h_force
            d["h_cmd"][i] = out.h_cmd
            d["s_path"][i] = s_path
            d["tcp_pos"][i] = p
            d["tcp_quat"][i] = _quat(R)
            d["ref_pos"][i] = base + h_ref * n
            d["cmd_pos"][i] = p_cmd
            d["q"][i] = reading.q
            d["q_cmd"][i] = q_cmd
            d["contact"][i] = float(out.contact)

            if f_norm > scn.safety.force_limit:
                result.status = "unstable"
                result.reason = (f"contact force {f_norm:.1f} N over the safety limit "
                                 f"{scn.safety.force_limit:.0f} N at t = {t:.3f} s")
                break
            backend.command(q_cmd)
            backend.step()
            if trace.n - last_obs >= observe_every:
                for ob in observers:
                    ob.on_ticks(trace, last_obs, trace.n)
                last_obs = trace.n
                if progress:
                    progress(trace.n / n_ticks)
    except BackendError as exc:
        result.status, result.reason = "failed", str(exc)
    except KeyboardInterrupt:
        result.status, result.reason = "failed", "interrupted (Ctrl-C)"
    finally:
        backend.close()
        if trace.n > last_obs:
            for ob in observers:
                ob.on_ticks(trace, last_obs, trace.n)
        trace.meta.update(planner.phases())
        trace.meta["backend_events"] = list(getattr(backend, "events", []))
        trace.meta["status"] = result.status
        trace.meta["reason"] = result.reason
        for ob in observers:
            ob.on_end(trace)
    result.wall_time = time.perf_counter() - t0_wall
    if progress:
        progress(1.0)
    return result


def _quat(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, R.ravel())
    return q
