"""`cfpc-bench identify`: measure a cell (a real UR over RTDE, the emulator, or the simulation) and write the
world profile that makes the simulation that cell (docs/identify.md).

The procedure drives the arm through the Backend interface only (reset / read / command / step), so every
command passes the backend's own safety layer (RTDE: workspace box, joint speed, force limit, stale-data
watchdog, link loss); it also checks its whole plan against the box and the joint-speed limit before
anything moves, for every backend. Phases, each recorded per control tick (t, local clock, q, qd, the
command sent after the reading, wrench, f_true):

1. `rest`: the arm still at the start pose (the scenario's, above the nominal surface), the tool in free
   space: the sensor's noise, resolution, bias, drift, sample rate and spectrum;
   `poses` (unless turned off): the TCP lifted a little along the tool axis, the tool held still at a few
   orientations tilted about the TCP: the tool's mass and centre of mass and the sensor's bias (the gravity
   compensation parameters) from the mean reading at each;
2. `servo`: small joint steps (every joint together, ramped at the joint-speed limit) then an exponential
   chirp of a few mrad, with the servoJ lookahead / gain of the scenario's robot profile (what the
   benchmark sends): delay and bandwidth per joint, and the ur-servoj model's delay and smoothing fitted
   against the simulated ideal arm driven by the same commands;
3. `touch` (optional): a guarded approach along the tool axis (fast down to a clearance above the nominal
   surface, then slow) until the contact force reaches a set value, a hold, and a slow retreat: the contact
   stiffness and where the surface is against the nominal.

An interrupt (KeyboardInterrupt) or a backend failure (a stale robot, a safety stop) ends the procedure:
the backend is closed (the RTDE backend sends servoStop), what was measured is kept and analysed.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cfpc_mj.analysis import identify as fit
from cfpc_mj.backends.base import BackendError
from cfpc_mj.errors import CfpcError
from cfpc_mj.experiments.case import with_overrides
from cfpc_mj.scene import model as scene_model
from cfpc_mj.scene.scenario import (
    ROBOT_PROFILE_INFO,
    ROBOT_PROFILES,
    SENSOR_PROFILES,
    Scenario,
)

PHASES = ("rest", "poses", "servo", "touch")


class IdentifyError(CfpcError, ValueError):
    """Bad input to identify (a box the start pose is outside of, a plan over the speed limit)."""


@dataclass(frozen=True)
class IdentifyConfig:
    """rest_s: time at rest (s), after settle_s still at the start pose (not recorded: the arm comes
    to rest after the reset, its servos take up the arm's weight). step_mrad / step_hold_s / n_steps: joint
    steps (every joint, alternating signs) up and back, n_steps pairs. chirp_mrad / chirp_f0 / chirp_f1 /
    chirp_s: exponential chirp (amplitude capped so that no joint exceeds 80% of max_joint_speed; f1 at
    most 0.3 x control rate).
    max_joint_speed: rad/s of any command. box_lo / box_hi: TCP box (m, base frame) no command may leave.
    touch: do the touch phase; touch_speed / touch_fast_speed (m/s), touch_clearance (m above the nominal
    surface where the slow approach starts), touch_force (N: stop), touch_max_extra (m below the nominal
    surface at most), touch_hold_s (s at the stop).
    poses: do the poses phase; pose_tilt_deg: tilt of the tool about the TCP (deg; the poses tilt it about its
    x and its y axis, each way); pose_lift: the TCP raised along the tool axis first (m); pose_settle_s /
    pose_hold_s: s still at each pose before / while its reading is averaged."""

    rest_s: float = 4.0
    settle_s: float = 0.6
    step_mrad: float = 2.0
    step_hold_s: float = 0.4
    n_steps: int = 2
    chirp_mrad: float = 2.0
    chirp_f0: float = 0.5
    chirp_f1: float = 40.0
    chirp_s: float = 8.0
    max_joint_speed: float = 0.5
    box_lo: tuple[float, float, float] | None = None
    box_hi: tuple[float, float, float] | None = None
    touch: bool = False
    touch_speed: float = 0.002
    touch_fast_speed: float = 0.01
    touch_clearance: float = 0.005
    touch_force: float = 10.0
    touch_max_extra: float = 0.01
    touch_hold_s: float = 0.5
    poses: bool = True
    pose_tilt_deg: float = 30.0
    pose_lift: float = 0.015
    pose_settle_s: float = 0.4
    pose_hold_s: float = 1.0


#: Half-width of the default TCP box around the start pose (m); touch: down to its deepest point.
DEFAULT_BOX_HALF = 0.04
JOINT_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def start_pose(scn: Scenario, kin) -> np.ndarray:
    """The scenario's start pose (joint angles, rad): start_height above the nominal surface at s_start,
    tool normal to it (as the control loop and the emulator start)."""
    from cfpc_mj.backends.sim import nominal_surface
    from cfpc_mj.scene.path import tool_rotation

    nominal = nominal_surface(scn)
    s0, h0 = scn.path.s_start, scn.path.start_height
    return kin.solve_ik(np.array(scene_model.HOME_Q), nominal.point(s0) + h0 * nominal.normal(s0),
                        tool_rotation(nominal, s0))


# --------------------------------------------------------------------------------------------------
# The plan
# --------------------------------------------------------------------------------------------------
@dataclass
class Plan:
    """The commands of the rest, poses and servo phases (n x 6, one per tick; poses None: not done), the
    named segments of the servo phase ((name, first tick, end tick) in it), the ticks of the poses phase
    whose readings are averaged ((name, first, end) per pose), and the touch's joint-space line (q at depth
    0 and at its deepest point, the depths of its fast and slow parts)."""

    q0: np.ndarray
    dt: float
    rest: np.ndarray
    servo: np.ndarray
    segments: list[tuple[str, int, int]]
    chirp_f1: float
    touch: dict | None = None
    notes: list[str] = field(default_factory=list)
    poses: np.ndarray | None = None
    pose_holds: list[tuple[str, int, int]] = field(default_factory=list)


def make_plan(scn: Scenario, cfg: IdentifyConfig, kin, dt: float) -> Plan:
    """The excitation for a control period dt (s), checked against the box and the speed limit
    (IdentifyError, before anything moves)."""
    q0 = start_pose(scn, kin)
    n_rest = int(round(cfg.rest_s / dt))
    rest = np.repeat(q0[None], n_rest, axis=0)
    vmax = 0.8 * cfg.max_joint_speed
    A = cfg.step_mrad * 1e-3
    n_ramp = max(int(math.ceil(A / (vmax * dt))), 1)
    n_hold = int(round(cfg.step_hold_s / dt))
    rows, segs = [], []

    def add(name: str, block: np.ndarray) -> None:
        start = sum(len(r) for r in rows)
        rows.append(block)
        segs.append((name, start, start + len(block)))

    add("settle", np.repeat(q0[None], int(round(0.2 / dt)), axis=0))
    ramp = (np.arange(1, n_ramp + 1) / n_ramp)[:, None]
    for i in range(cfg.n_steps):
        up = np.vstack([q0 + A * JOINT_SIGNS * ramp, np.repeat((q0 + A * JOINT_SIGNS)[None], n_hold, axis=0)])
        down = np.vstack([q0 + A * JOINT_SIGNS * (1 - ramp), np.repeat(q0[None], n_hold, axis=0)])
        add(f"step_up_{i}", up)
        add(f"step_down_{i}", down)
    f1 = min(cfg.chirp_f1, 0.3 / dt)
    n_ch = int(round(cfg.chirp_s / dt))
    tt = np.arange(n_ch) * dt
    k = math.log(f1 / cfg.chirp_f0) / cfg.chirp_s
    phase = 2 * math.pi * cfg.chirp_f0 * (np.exp(k * tt) - 1) / k
    freq = cfg.chirp_f0 * np.exp(k * tt)
    amp = np.minimum(cfg.chirp_mrad * 1e-3, vmax / (2 * math.pi * freq) * 0.9)
    fade = np.clip(np.minimum(tt, tt[-1] - tt) / 0.3, 0, 1)
    add("chirp", q0 + (amp * fade * np.sin(phase))[:, None] * JOINT_SIGNS)
    add("end", np.repeat(q0[None], int(round(0.5 / dt)), axis=0))
    servo = np.vstack(rows)
    plan = Plan(q0=q0, dt=dt, rest=rest, servo=servo, segments=segs, chirp_f1=f1)
    if cfg.poses:
        plan.poses, plan.pose_holds = pose_plan(q0, cfg, kin, dt)
    if cfg.touch:
        from cfpc_mj.backends.sim import nominal_surface

        p0, R0 = kin.tcp_pose(q0)
        z = R0[:, 2].copy()  # the tool axis, into the surface
        nominal = nominal_surface(scn)
        s0 = scn.path.s_start
        h0 = float((p0 - nominal.point(s0)) @ nominal.normal(s0))  # start above the nominal surface (m)
        d_fast = max(h0 - cfg.touch_clearance, 0.0)
        d_max = h0 + cfg.touch_max_extra
        q_end = kin.solve_ik(q0, p0 + d_max * z, R0)
        plan.touch = dict(q0=q0, q_end=q_end, d_fast=d_fast, d_max=d_max, h0=h0, z=z, p0=p0)
    check_plan(plan, cfg, kin)
    return plan


def _rot(axis: int, angle: float) -> np.ndarray:
    """Rotation by angle (rad) about the coordinate axis 0 (x), 1 (y) or 2 (z)."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R if axis != 1 else R.T  # about y the sine terms swap sign (z x x = y)


def smooth_move(path: np.ndarray, vmax: float, dt: float) -> np.ndarray:
    """Commands (one per tick, the first excluded) along a joint-space polyline `path` (k x 6, rad) with a
    cosine time law: at rest at both ends, no joint faster than vmax (rad/s) on any tick. The polyline is
    parameterised by its max-norm length, so a tick's largest joint step never exceeds the law's step."""
    seg = np.max(np.abs(np.diff(path, axis=0)), axis=1)
    s_knots = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(s_knots[-1])
    if L == 0.0:
        return np.zeros((0, path.shape[1]))
    n = max(int(math.ceil(math.pi * L / (2.0 * vmax * dt))), 1)  # peak speed of the law: pi L / (2 n dt)
    s = 0.5 * L * (1.0 - np.cos(math.pi * np.arange(1, n + 1) / n))
    return np.column_stack([np.interp(s, s_knots, path[:, j]) for j in range(path.shape[1])])


def pose_plan(q0: np.ndarray, cfg: IdentifyConfig, kin, dt: float) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """The poses phase: from q0 the TCP up the tool axis by pose_lift, then the tool tilted by
    pose_tilt_deg about the TCP (about its own x, y, then -x, -y: gravity turns in the sensor frame both
    ways about both axes, which separates the mass from the z bias and each centre-of-mass coordinate from
    the torque biases), still at each for pose_settle_s + pose_hold_s, back to the lifted pose and down to
    q0. Moves are inverse-kinematics waypoints every degree, joined by smooth_move at 80 % of the speed
    limit. Returns the commands and the averaged ticks per pose ((name, first, end))."""
    from scipy.spatial.transform import Rotation, Slerp

    if not 5.0 <= cfg.pose_tilt_deg <= 45.0:
        raise IdentifyError(f"pose tilt {cfg.pose_tilt_deg:g} deg: between 5 and 45 deg (a smaller tilt does not "
                            "separate the tool's mass from the sensor's bias)")
    p0, R0 = (np.array(x) for x in kin.tcp_pose(q0))
    p_up = p0 - cfg.pose_lift * R0[:, 2]  # the tool axis points into the part
    th = math.radians(cfg.pose_tilt_deg)
    poses = [("level", R0), ("tilt +x", R0 @ _rot(0, th)), ("tilt +y", R0 @ _rot(1, th)),
             ("tilt -x", R0 @ _rot(0, -th)), ("tilt -y", R0 @ _rot(1, -th))]
    vmax = 0.8 * cfg.max_joint_speed
    n_settle, n_hold = int(round(cfg.pose_settle_s / dt)), int(round(cfg.pose_hold_s / dt))
    rows: list[np.ndarray] = []
    holds: list[tuple[str, int, int]] = []
    q, p, R = q0.copy(), p0, R0

    def move_to(p1: np.ndarray, R1: np.ndarray) -> None:
        nonlocal q, p, R
        ang = float(np.linalg.norm(Rotation.from_matrix(R.T @ R1).as_rotvec()))
        k = max(int(math.ceil(math.degrees(ang))), int(math.ceil(float(np.linalg.norm(p1 - p)) / 0.002)), 1)
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R, R1])))
        path = [q]
        for a in np.arange(1, k + 1) / k:
            path.append(kin.solve_ik(path[-1], p + a * (p1 - p), slerp([a]).as_matrix()[0]))
        rows.append(smooth_move(np.array(path), vmax, dt))
        q, p, R = path[-1], p1, R1

    for name, R1 in poses:
        move_to(p_up, R1)
        start = sum(len(r) for r in rows)
        rows.append(np.repeat(q[None], n_settle + n_hold, axis=0))
        holds.append((name, start + n_settle, start + n_settle + n_hold))
    move_to(p_up, R0)
    move_to(p0, R0)
    rows.append(np.repeat(q0[None], n_settle, axis=0))
    return np.vstack(rows), holds


def touch_q(plan: Plan, depth: float) -> np.ndarray:
    """Joints at `depth` (m) along the touch line (interpolated in joint space; the TCP stays on the
    straight line within micrometres over these few centimetres)."""
    t = plan.touch
    return t["q0"] + (depth / t["d_max"]) * (t["q_end"] - t["q0"])


def check_plan(plan: Plan, cfg: IdentifyConfig, kin) -> None:
    """Every planned command inside the box, no step over the joint-speed limit; IdentifyError if not."""
    lo = np.asarray(cfg.box_lo, dtype=float)
    hi = np.asarray(cfg.box_hi, dtype=float)
    p0, _ = kin.tcp_pose(plan.q0)
    if np.any(p0 < lo) or np.any(p0 > hi):
        raise IdentifyError(f"the start pose's TCP {np.round(p0, 4).tolist()} m is outside the box "
                            f"{np.round(lo, 4).tolist()} .. {np.round(hi, 4).tolist()} m")
    allq = np.vstack([plan.rest] + ([plan.poses] if plan.poses is not None else []) + [plan.servo])
    speed = float(np.max(np.abs(np.diff(np.vstack([plan.q0[None], allq]), axis=0)))) / plan.dt
    if speed > cfg.max_joint_speed:
        raise IdentifyError(f"the excitation needs {speed:.3f} rad/s, over --max-joint-speed {cfg.max_joint_speed:g}")
    pts = [kin.tcp_pose(q)[0] for q in plan.servo[::5]]
    if plan.poses is not None:
        pts += [kin.tcp_pose(q)[0] for q in plan.poses[::5]]
    if plan.touch is not None:
        pts += [kin.tcp_pose(touch_q(plan, d))[0] for d in np.linspace(0, plan.touch["d_max"], 20)]
        if max(cfg.touch_fast_speed, cfg.touch_speed) * plan.dt / plan.touch["d_max"] * float(
                np.max(np.abs(plan.touch["q_end"] - plan.q0))) / plan.dt > cfg.max_joint_speed:
            raise IdentifyError("the touch approach speed needs more than --max-joint-speed")
    P = np.array(pts)
    out = np.any((P < lo) | (P > hi), axis=1)
    if np.any(out):
        bad = P[np.flatnonzero(out)[0]]
        raise IdentifyError(f"the plan leaves the box: TCP {np.round(bad, 4).tolist()} m outside "
                            f"{np.round(lo, 4).tolist()} .. {np.round(hi, 4).tolist()} m (widen --box-mm, or "
                            "lower --touch-max-extra-mm)")
    plan.notes.append(f"TCP range of the plan: {np.round(P.min(axis=0), 4).tolist()} .. "
                      f"{np.round(P.max(axis=0), 4).tolist()} m; largest joint speed {speed:.3f} rad/s")


def plan_text(plan: Plan, cfg: IdentifyConfig, scn: Scenario) -> list[str]:
    """What identify will do, line by line (for --dry-run and the report)."""
    dt = plan.dt
    rb = scn.robot
    lines = [f"start pose q0 = {np.round(plan.q0, 4).tolist()} rad (the scenario's, "
             f"{scn.path.start_height * 1e3:.0f} mm above the nominal surface)",
             f"servoJ at {1 / dt:g} Hz with lookahead {rb.lookahead_time:g} s, gain {rb.gain:g} (the scenario's "
             f"robot profile {rb.profile!r}, as the benchmark sends)",
             f"box {np.round(cfg.box_lo, 4).tolist()} .. {np.round(cfg.box_hi, 4).tolist()} m; joint speed at most "
             f"{cfg.max_joint_speed:g} rad/s",
             f"1. rest: {len(plan.rest) * dt:.1f} s still at q0 (sensor noise, resolution, bias, drift, spectrum)",
             (f"   poses: the TCP {cfg.pose_lift * 1e3:g} mm up the tool axis, the tool tilted "
              f"{cfg.pose_tilt_deg:g} deg about the TCP (+x, +y, -x, -y) and level, "
              f"{cfg.pose_settle_s + cfg.pose_hold_s:g} s still at each (tool mass, centre of mass, bias); "
              f"{len(plan.poses) * dt:.1f} s in all" if plan.poses is not None else "   poses: not asked for"),
             f"2. servo: {cfg.n_steps} x steps of +-{cfg.step_mrad:g} mrad on every joint (signs "
             f"{JOINT_SIGNS.astype(int).tolist()}), held {cfg.step_hold_s:g} s; chirp {cfg.chirp_f0:g}-"
             f"{plan.chirp_f1:g} Hz over {cfg.chirp_s:g} s, at most {cfg.chirp_mrad:g} mrad; "
             f"{len(plan.servo) * dt:.1f} s in all"]
    if plan.touch is not None:
        t = plan.touch
        lines.append(f"3. touch: down the tool axis at {cfg.touch_fast_speed * 1e3:g} mm/s for "
                     f"{t['d_fast'] * 1e3:.1f} mm, "
                     f"then {cfg.touch_speed * 1e3:g} mm/s until the force reaches {cfg.touch_force:g} N (at most "
                     f"{t['d_max'] * 1e3:.1f} mm down: {cfg.touch_max_extra * 1e3:g} mm below the nominal surface), "
                     f"hold {cfg.touch_hold_s:g} s, back up")
    else:
        lines.append("3. touch: not asked for (--touch)")
    return lines + plan.notes


# --------------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------------
class Recording:
    """Per-tick lists of one phase; `arrays()` as numpy arrays."""

    FIELDS = ("t", "mono", "q", "qd", "cmd", "wrench", "f_true")

    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in self.FIELDS}
        self.extra: dict[str, object] = {}

    def add(self, r, cmd: np.ndarray) -> None:
        d = self.rows
        d["t"].append(r.t)
        d["mono"].append(time.monotonic())
        d["q"].append(np.asarray(r.q, dtype=float))
        d["qd"].append(np.asarray(r.qd, dtype=float))
        d["cmd"].append(np.asarray(cmd, dtype=float).copy())
        d["wrench"].append(np.asarray(r.wrench, dtype=float))
        d["f_true"].append(r.f_true)

    def __len__(self) -> int:
        return len(self.rows["t"])

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self.rows.items():
            shape = (0, 6) if k in ("q", "qd", "cmd", "wrench") else (0,)
            out[k] = np.array(v, dtype=float) if v else np.zeros(shape)
        return out


@dataclass
class Outcome:
    """status: ok | interrupted | stopped (backend failure); reason; recordings by phase; complete: the
    phases that ran to their end."""

    status: str = "ok"
    reason: str = ""
    recordings: dict[str, Recording] = field(default_factory=dict)
    complete: list[str] = field(default_factory=list)
    touch_info: dict = field(default_factory=dict)


def run_procedure(backend, plan: Plan, cfg: IdentifyConfig, kin, echo: Callable[[str], None] = lambda s: None,
                  on_tick: Callable[[str, int], None] | None = None) -> Outcome:
    """Run the plan on the backend. Never raises for an interrupt or a backend failure: the outcome says
    what happened and holds what was recorded. The backend is closed at the end, whatever happened."""
    out = Outcome()
    phase = "reset"

    def tick(rec: Recording, cmd: np.ndarray) -> object:
        r = backend.read()
        rec.add(r, cmd)
        backend.command(cmd)
        backend.step()
        if on_tick is not None:
            on_tick(phase, len(rec))
        return r

    try:
        echo("moving to the start pose")
        backend.reset(plan.q0)
        phase = "settle"
        settle = Recording()
        for _ in range(int(round(cfg.settle_s / plan.dt))):  # not recorded: the arm comes to rest
            tick(settle, plan.q0)
        for phase, cmds in (("rest", plan.rest), ("poses", plan.poses), ("servo", plan.servo)):
            if cmds is None:
                continue
            echo(f"{phase}: {len(cmds) * plan.dt:.1f} s")
            rec = out.recordings[phase] = Recording()
            for c in cmds:
                tick(rec, c)
            out.complete.append(phase)
        if plan.touch is not None:
            phase = "touch"
            echo("touch: guarded approach")
            rec = out.recordings["touch"] = Recording()
            _touch(plan, cfg, kin, rec, tick, out.touch_info)
            out.complete.append("touch")
    except KeyboardInterrupt:
        out.status, out.reason = "interrupted", f"interrupted during {phase}"
    except BackendError as exc:
        out.status, out.reason = "stopped", f"the backend stopped during {phase}: {exc}"
    finally:
        try:
            backend.close()  # RTDE: servoStop, stopScript
        except Exception as exc:  # noqa: BLE001 - the outcome is reported whatever the close did
            out.reason += f" (close: {exc})"
    return out


def _touch(plan: Plan, cfg: IdentifyConfig, kin, rec: Recording, tick, info: dict) -> None:
    """The guarded approach, hold and retreat (see module doc); records into rec, fills info."""
    dt = plan.dt
    t = plan.touch
    R_ws = kin.sensor_rotation(plan.q0)
    z_s = R_ws.T @ t["z"]  # the tool axis in the sensor frame
    # zero: the readings at the start pose just before the approach
    w0 = []
    for _ in range(int(round(0.3 / dt))):
        r = tick(rec, plan.q0)
        w0.append(r.wrench)
    w0 = np.mean(w0, axis=0)
    info.update(w0=w0.tolist(), z_s=z_s.tolist(), n_zero=len(rec))
    depth, recent = 0.0, []
    stop_depth, reason = None, "no contact"
    while depth < t["d_max"]:
        v = cfg.touch_fast_speed if depth < t["d_fast"] else cfg.touch_speed
        if v == cfg.touch_speed and "i_slow" not in info:
            info["i_slow"] = len(rec) + int(round(0.1 / dt))  # after the deceleration's transient
        depth = min(depth + v * dt, t["d_max"])
        r = tick(rec, touch_q(plan, depth))
        f = float((np.asarray(r.wrench) - w0)[:3] @ z_s)  # compressive force along the tool axis (N)
        recent = (recent + [f])[-5:]
        if len(recent) == 5 and float(np.mean(recent)) >= cfg.touch_force:
            stop_depth, reason = depth, "force reached"
            break
    info.update(stop_reason=reason, stop_depth=stop_depth, i_stop=len(rec))
    hold_at = depth
    for _ in range(int(round(cfg.touch_hold_s / dt))):
        tick(rec, touch_q(plan, hold_at))
    info["i_hold_end"] = len(rec)
    # the retreat: slowly for 1.5x the way the force took, then at the fast speed back to the start
    slow_to = max(hold_at - 1.5 * max(hold_at - t["d_fast"], 0.0), 0.0)
    slow_to = max(min(slow_to, hold_at - 0.0005), 0.0)
    while depth > 0:
        v = cfg.touch_speed if depth > slow_to else cfg.touch_fast_speed
        if v != cfg.touch_speed and "i_slow_end" not in info:
            info["i_slow_end"] = len(rec)
        depth = max(depth - v * dt, 0.0)
        tick(rec, touch_q(plan, depth))
    for _ in range(int(round(0.3 / dt))):
        tick(rec, plan.q0)


# --------------------------------------------------------------------------------------------------
# Analysis of the recordings
# --------------------------------------------------------------------------------------------------
def held_sample_rate(t: np.ndarray, wrench: np.ndarray, control_rate: float, min_pairs: int = 100) -> float | None:
    """The sensor's own sample rate (Hz) from readings one robot tick apart: the share of them that repeat the
    previous reading (all six axes) is 1 - rate / control_rate. Over RTDE a reading now and then misses a robot
    tick, and two readings two ticks apart never share a sample of a sensor at half the rate: counted with the
    others (analysis.identify.sensor_at_rest), they read a 250 Hz sensor at 280-320 Hz. None with fewer than
    min_pairs such pairs."""
    t = np.asarray(t, dtype=float)
    w = np.asarray(wrench, dtype=float)
    idx = fit.unique_samples(t)
    t, w = t[idx], w[idx]
    if len(t) < 2:
        return None
    one = np.round(np.diff(t) * control_rate) == 1
    if np.count_nonzero(one) < min_pairs:
        return None
    same = np.all(np.diff(w, axis=0) == 0, axis=1)
    return float(control_rate * (1.0 - np.count_nonzero(same & one) / np.count_nonzero(one)))


def analyse_rest(a: dict[str, np.ndarray], control_rate: float, tool, kin) -> dict:
    """The sensor at rest; its bias with `tool` (ToolParams: the scenario's, as the loop would compensate)."""
    from cfpc_mj.robot.estimator import GravityCompensator

    res = fit.sensor_at_rest(a["t"], a["wrench"], control_rate)
    rate = held_sample_rate(a["t"], a["wrench"], control_rate)
    if rate is not None and rate < 0.97 * control_rate and res["sample_rate_hz"] > 0:  # a sensor slower than the loop
        # the spectrum was read at the biased rate: its frequencies (and the fitted bandwidth) scale with it
        scale = rate / res["sample_rate_hz"]
        res.update(sample_rate_hz=rate, bandwidth_hz=res["bandwidth_hz"] * scale,
                   psd_f=np.asarray(res["psd_f"]) * scale)
    comp = GravityCompensator(tool)
    R = kin.sensor_rotation(a["q"][0])
    means = np.array([ax["mean"] for ax in res["axes"]])
    res["bias"] = (means + comp.gravity_wrench(R)).tolist()  # the reading less the tool's weight
    return res


def analyse_poses(a: dict[str, np.ndarray], plan: Plan, kin) -> dict | None:
    """The tool's load from the poses phase: per pose the mean raw reading over its held ticks and the sensor's
    rotation at the mean measured joints there; fit.fit_tool_load. None if it cannot be fitted."""
    from cfpc_mj.robot.estimator import GRAVITY_Z

    R, W, names = [], [], []
    for name, i0, i1 in plan.pose_holds:
        if i1 > len(a["t"]) or i1 - i0 < 5:
            continue
        idx = np.arange(i0, i1)
        R.append(kin.sensor_rotation(np.mean(a["q"][idx], axis=0)))
        W.append(np.mean(a["wrench"][idx], axis=0))
        names.append(name)
    res = fit.fit_tool_load(R, W, GRAVITY_Z)
    # a fit a scenario cannot hold (grinder.tool_mass 0.35-20 kg, tool_com within 0.3 m): the poses did not
    # measure a tool (a contact, a loose sensor); nothing is written rather than a world file that fails
    if res is None or not 0.35 < res["mass"] <= 20.0 or max(abs(c) for c in res["com"]) > 0.3:
        return None
    res.update(names=names, mean_wrench=np.array(W), R_ws=np.array(R))
    return res


def servo_grid(a: dict[str, np.ndarray], dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(grid, held commands, actual q on the grid, command stamps) of a servo recording."""
    mono = a["mono"] if np.any(np.diff(a["t"]) <= 0) or not np.allclose(np.diff(a["t"]), dt, rtol=1e-3) else None
    ts = fit.command_stamps(a["t"], mono)
    grid, q = fit.on_grid(a["t"], a["q"], dt)
    c = fit.held_on_grid(ts, a["cmd"], grid)
    return grid, c, q, ts


def ideal_response(scn: Scenario, c: np.ndarray, settle_s: float = 0.5) -> tuple[np.ndarray, int]:
    """The simulated ideal arm (servo: ideal), settled at the first command c[0] (its gravity sag as the
    measured arm's), driven by the commands c (one a control tick), read every physics step: (joints at
    each physics step, physics steps per control tick). Joints at row k x n are those of the reading
    before command k."""
    from cfpc_mj.backends.sim import SimBackend

    dt_phys = scn.timing.physics_dt
    n = int(round(1.0 / (scn.timing.control_rate * dt_phys)))
    d = scn.model_dump()
    d["robot"] = {"profile": "ideal", "arm": scn.robot.arm}
    d["timing"] = {**d["timing"], "control_rate": 1.0 / dt_phys}
    be = SimBackend(type(scn).model_validate(d))
    be.reset(c[0])
    for _ in range(int(round(settle_s / dt_phys))):
        be.command(c[0])
        be.step()
    out = np.empty((len(c) * n, c.shape[1]))
    for k in range(len(c)):
        for i in range(n):
            out[k * n + i] = be.read().q
            be.command(c[k])
            be.step()
    be.close()
    return out, n


def analyse_servo(a: dict[str, np.ndarray], plan: Plan, scn: Scenario) -> dict:
    dt = plan.dt
    grid, c, q, ts = servo_grid(a, dt)
    t_cmd0 = ts[0]
    segs = {name: (t_cmd0 + s0 * dt, t_cmd0 + s1 * dt) for name, s0, s1 in plan.segments}
    steps = [(s0, s1) for n, s0, s1 in plan.segments if n.startswith("step_")]
    n_rec = len(a["t"])
    delays = fit.step_delays(a["t"], a["q"], ts, a["cmd"], [(s0, min(s1, n_rec)) for s0, s1 in steps if s0 < n_rec])
    delay_j = np.nanmedian(delays, axis=0)
    ca, cb = segs["chirp"]
    sel = (grid >= ca) & (grid < cb + 0.3)
    f, H = fit.frequency_response(grid[sel], c[sel], q[sel], plan_f_lo(plan), plan.chirp_f1)
    bw_j = fit.bandwidth_from_response(f, H)
    # the servo model against the ideal arm driven by the same commands (from rest at the first one)
    q_ideal, n_sub = ideal_response(scn, c)
    dt_f = dt / n_sub
    sf = fit.fit_servo_model(q_ideal, q, dt_f, upsample=n_sub)
    model = (fit.apply_servo_model(q_ideal - q_ideal[0], dt_f, sf.delay_s, sf.tau_s) + q[0])[::n_sub][:len(q)]
    f_m, H_m = fit.frequency_response(grid[sel], c[sel], model[sel], plan_f_lo(plan), plan.chirp_f1)
    return dict(delay_s=delays, delay_joint_s=delay_j, bandwidth_joint_hz=bw_j, f=f, H=H, H_model=H_m,
                fit=sf, grid=grid, c=c, q=q, q_model=model, segments=segs)


def plan_f_lo(plan: Plan) -> float:
    return 0.5


def analyse_touch(a: dict[str, np.ndarray], plan: Plan, info: dict, cfg: IdentifyConfig, kin,
                  noise: float | None) -> dict:
    t = plan.touch
    z, p0 = t["z"], t["p0"]
    depth = np.array([(kin.tcp_pose(qk)[0] - p0) @ z for qk in a["q"]])
    w0, z_s = np.asarray(info["w0"]), np.asarray(info["z_s"])
    force = (a["wrench"] - w0)[:, :3] @ z_s
    n0 = info.get("n_zero", 0)
    sig = noise if noise is not None and math.isfinite(noise) else float(np.std(force[:n0])) if n0 > 2 else 0.0
    f_lo = min(max(0.25 * cfg.touch_force, 4.0 * sig), 0.8 * cfg.touch_force)
    # the slow part only (approach, hold, retreat): chosen by where the arm was, not by the force
    a0, a1 = info.get("i_slow", n0), info.get("i_slow_end", len(force))
    res = fit.fit_stiffness(depth[a0:a1], force[a0:a1], f_lo)
    res.update(depth=depth, force=force, f_lo=f_lo, h0=t["h0"], stop_reason=info.get("stop_reason"))
    # the surface against the nominal: the nominal surface is h0 down the tool axis from the start
    res["surface_offset"] = t["h0"] - res["d0"]  # true minus nominal along the normal (m)
    return res


# --------------------------------------------------------------------------------------------------
# The world file and the report
# --------------------------------------------------------------------------------------------------
def nearest_sensor(noise_force: float) -> str:
    return min(SENSOR_PROFILES, key=lambda k: abs(math.log(max(SENSOR_PROFILES[k]["noise_force"], 1e-6)
                                                         / max(noise_force, 1e-6))))


def world_sections(scn: Scenario, rest: dict | None, servo: dict | None, touch: dict | None,
                   plan: Plan, poses: dict | None = None) -> tuple[dict, list[str]]:
    """The world file's sections from what was identified, and notes. With the poses fitted, the sensor's
    bias is the fit's (its reading less the identified tool's weight) and `tool:` holds the tool's mass and
    centre of mass."""
    world: dict = {}
    notes: list[str] = []
    if servo is not None:
        sf = servo["fit"]
        cycle = max(scn.robot.cycle_hz, 1.0 / plan.dt)
        cycles, n = fit.delay_cycles(sf.delay_s, cycle)
        notes += n
        # the servoJ settings identify sent stay what the profile sends; the measured smoothing is its own
        # field (run --backend rtde --world sends what was measured with, the simulation smooths as measured)
        fields = dict(servo="ur-servoj", cycle_hz=float(cycle), delay_cycles=cycles,
                      lookahead_time=scn.robot.lookahead_time, gain=scn.robot.gain,
                      servo_tau=_r(min(max(sf.tau_s, 1e-4), 0.5)))
        if sf.delay_s < 0.5 / cycle and sf.tau_s < 0.002:
            fields = dict(servo="ideal", cycle_hz=float(cycle), delay_cycles=0,
                          lookahead_time=scn.robot.lookahead_time, gain=scn.robot.gain)
        world["robot"] = {"arm": scn.robot.arm, **fields}
    if rest is not None:
        ax = rest["axes"]
        nf = float(np.mean([ax[j]["noise"] for j in range(3)]))
        nt = float(np.mean([ax[j]["noise"] for j in range(3, 6)]))
        qf = float(np.median([ax[j]["quant"] for j in range(3)]))
        qt = float(np.median([ax[j]["quant"] for j in range(3, 6)]))
        walk_f = _nanmean([ax[j]["walk"] for j in range(3)])
        walk_t = _nanmean([ax[j]["walk"] for j in range(3, 6)])
        rate = rest["sample_rate_hz"]
        ctrl = 1.0 / plan.dt
        world["sensor"] = dict(
            noise_force=_r(nf), noise_torque=_r(nt), quant_force=_r(qf), quant_torque=_r(qt),
            bias_force=[_r(x) for x in rest["bias"][:3]], bias_torque=[_r(x) for x in rest["bias"][3:]],
            bias_drift_force=_r(walk_f if math.isfinite(walk_f) else 0.0),
            bias_drift_torque=_r(walk_t if math.isfinite(walk_t) else 0.0),
            bandwidth_hz=_r(rest["bandwidth_hz"]),
            sample_rate_hz=_r(0.0 if rate > 0.97 * ctrl else round(rate, 1)),
            lag_ticks=scn.sensor.lag_ticks)
    if poses is not None:
        if "sensor" in world:
            world["sensor"].update(bias_force=[_r(x) for x in poses["bias"][:3]],
                                   bias_torque=[_r(x) for x in poses["bias"][3:]])
        world["tool"] = dict(mass=_r(poses["mass"], 4), com=[round(float(x), 5) for x in poses["com"]])
        if poses["cond"] < 0.05:
            notes.append(f"the poses barely turn gravity in the sensor frame (design {poses['cond']:.3f} of its "
                         "best): the tool's figures are poorly determined; a larger --pose-tilt-deg helps")
    if touch is not None and math.isfinite(touch.get("k", float("nan"))) and touch["k"] > 0:
        world["surface"] = dict(k_e=_r(touch["k"]))
    return world, notes


def _nanmean(v: list[float]) -> float:
    v = [x for x in v if math.isfinite(x)]
    return float(np.mean(v)) if v else float("nan")


def _r(x: float, sig: int = 5) -> float:
    x = float(x)
    return 0.0 if x == 0 or not math.isfinite(x) else float(f"{x:.{sig}g}")


def save_recordings(out: Outcome, plan: Plan, out_dir: Path) -> list[Path]:
    from cfpc_mj.outputs import atomic_write_bytes

    paths = []
    for phase, rec in out.recordings.items():
        import io

        buf = io.BytesIO()
        arr = rec.arrays()
        extra = {}
        if phase == "servo":
            extra["segments"] = np.array(json.dumps(plan.segments))
        if phase == "poses":
            extra["holds"] = np.array(json.dumps(plan.pose_holds))
        np.savez_compressed(buf, **arr, complete=np.array(phase in out.complete), dt=np.array(plan.dt),
                            q0=plan.q0, **extra)
        paths.append(atomic_write_bytes(out_dir / f"{phase}.npz", buf.getvalue()))
    return paths


@dataclass
class Identified:
    """What identify found: the analyses by phase (None: not measured), the world sections, notes and
    the model-based profile figures of the identified robot (servo_response)."""

    rest: dict | None
    servo: dict | None
    touch: dict | None
    world: dict
    notes: list[str]
    profile_figures: dict | None
    poses: dict | None = None


def analyse(out: Outcome, plan: Plan, cfg: IdentifyConfig, scn: Scenario, kin,
            profile_figures: bool = True) -> Identified:
    """Fit every phase that ran to its end."""
    from cfpc_mj.robot.estimator import tool_params_for

    rest = servo = touch = poses = None
    if "rest" in out.complete:
        rest = analyse_rest(out.recordings["rest"].arrays(), 1.0 / plan.dt,
                            tool_params_for(scn.grinder.tool_mass, scn.grinder.tool_com), kin)
    if "poses" in out.complete:
        poses = analyse_poses(out.recordings["poses"].arrays(), plan, kin)
    if "servo" in out.complete:
        # the ideal arm the servo model is fitted against carries the identified tool (its inertia and
        # weight change the arm's own response: a 2.1 kg tool read as the 1.35 kg grinder put 0.8 ms of
        # the arm's dynamics into the fitted transport delay)
        ideal_scn = scn if poses is None else with_overrides(
            scn, (("grinder.tool_mass", poses["mass"]), ("grinder.tool_com", tuple(poses["com"]))))
        servo = analyse_servo(out.recordings["servo"].arrays(), plan, ideal_scn)
    if "touch" in out.complete:
        nf = float(np.mean([rest["axes"][j]["noise"] for j in range(3)])) if rest else None
        touch = analyse_touch(out.recordings["touch"].arrays(), plan, out.touch_info, cfg, kin, nf)
    world, notes = world_sections(scn, rest, servo, touch, plan, poses)
    figs = None
    if profile_figures and "robot" in world:
        from cfpc_mj.analysis.servo_response import servo_response, world_scenario

        w = world_scenario(robot=world["robot"], control_rate=1.0 / plan.dt)
        sr = servo_response(w)
        figs = dict(delay_ms=sr.delay_ms, bandwidth_hz=sr.bandwidth_hz, sine_delay_ms=sr.sine_delay_ms)
    return Identified(rest, servo, touch, world, notes, figs, poses)


def world_yaml(ident: Identified, out: Outcome, scn: Scenario) -> str:
    import yaml

    doc = {k: v for k, v in ident.world.items()}
    doc["identified"] = {
        "by": "cfpc-bench identify", "status": out.status, "phases": list(out.complete),
        "scenario": scn.name, "servoj_sent": {"lookahead_time": scn.robot.lookahead_time, "gain": scn.robot.gain},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    head = ("# World profile identified by `cfpc-bench identify` (docs/identify.md).\n"
            "# Use it in a scenario: `robot: {profile: THIS_FILE}` / `sensor: {profile: THIS_FILE}`,\n"
            "# or the whole world (robot, sensor, tool load, part stiffness): `run --world THIS_FILE`\n"
            "# (cfpc_mj.scene.scenario.apply_world).\n")
    return head + yaml.safe_dump(doc, sort_keys=False)


def summary(ident: Identified) -> dict:
    """The identified figures as plain numbers (for identify.json and the tests)."""
    s: dict = {}
    if ident.rest is not None:
        ax = ident.rest["axes"]
        s["sensor"] = dict(noise=[a["noise"] for a in ax], quant=[a["quant"] for a in ax],
                           bias=ident.rest["bias"], slope=[a["slope"] for a in ax],
                           slope_se=[a["slope_se"] for a in ax], walk=[a["walk"] for a in ax],
                           sample_rate_hz=ident.rest["sample_rate_hz"], bandwidth_hz=ident.rest["bandwidth_hz"])
    if ident.servo is not None:
        sv = ident.servo
        sf = sv["fit"]
        s["servo"] = dict(delay_joint_ms=(sv["delay_joint_s"] * 1e3).tolist(),
                          delay_ms=float(np.nanmean(sv["delay_joint_s"]) * 1e3),
                          bandwidth_joint_hz=sv["bandwidth_joint_hz"].tolist(),
                          bandwidth_hz=float(np.nanmean(sv["bandwidth_joint_hz"])),
                          model_delay_ms=sf.delay_s * 1e3, model_tau_ms=sf.tau_s * 1e3,
                          model_rel_rms=sf.rel_rms, model_per_joint_ms=[(a * 1e3, b * 1e3) for a, b in sf.per_joint])
    if ident.poses is not None:
        ps = ident.poses
        s["tool"] = dict(mass=ps["mass"], mass_se=ps["mass_se"], com_mm=[x * 1e3 for x in ps["com"]],
                         com_se_mm=[x * 1e3 for x in ps["com_se"]], bias=ps["bias"], bias_se=ps["bias_se"],
                         rms_force=ps["rms_force"], rms_torque=ps["rms_torque"], cond=ps["cond"],
                         n_poses=ps["n_poses"])
    if ident.touch is not None:
        tc = ident.touch
        s["touch"] = dict(k=tc["k"], k_se=tc["k_se"], surface_offset_mm=tc["surface_offset"] * 1e3,
                          surface_offset_se_mm=tc["d0_se"] * 1e3, n=tc["n"], stop_reason=tc["stop_reason"])
    if ident.profile_figures is not None:
        s["profile_figures"] = ident.profile_figures
    return s


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (np.floating, np.integer)):
        return _json_safe(x.item())
    return x


def write_outputs(out_dir: Path, out: Outcome, plan: Plan, cfg: IdentifyConfig, scn: Scenario,
                  ident: Identified | None) -> list[Path]:
    """Recordings (.npz per phase), world.yaml (if anything was identified), identify.json, identify.md
    and its plots."""
    from cfpc_mj.outputs import atomic_write_json, atomic_write_text

    paths = save_recordings(out, plan, out_dir)
    if ident is not None and ident.world:
        paths.append(atomic_write_text(out_dir / "world.yaml", world_yaml(ident, out, scn)))
    summ = summary(ident) if ident is not None else {}
    paths.append(atomic_write_json(out_dir / "identify.json", _json_safe(
        {"status": out.status, "reason": out.reason, "complete": out.complete, "config": asdict(cfg),
         "figures": summ, "world": ident.world if ident else {}, "notes": ident.notes if ident else []})))
    plots = _plots(out_dir, ident) if ident is not None else []
    paths += plots
    paths.append(atomic_write_text(out_dir / "identify.md", report_md(out, plan, cfg, scn, ident, plots)))
    return paths


def _plots(out_dir: Path, ident: Identified) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cfpc_mj.outputs import atomic_savefig

    paths = []
    if ident.poses is not None:
        paths.append(_tool_plot(out_dir, ident.poses, plt))
    if ident.rest is not None and len(ident.rest["psd_f"]):
        r = ident.rest
        fig, ax = plt.subplots(figsize=(7, 3.5))
        f, p = r["psd_f"], r["psd"]
        ax.loglog(f[1:], p[1:], lw=0.8, label="measured (force axes)")
        fs = r["sample_rate_hz"]
        if r["bandwidth_hz"] > 0:
            a = 1 - math.exp(-2 * math.pi * r["bandwidth_hz"] / fs)
            m = a ** 2 / np.abs(1 - (1 - a) * np.exp(-2j * np.pi * f / fs)) ** 2
        else:
            m = np.ones_like(f)
        m = m * np.exp(np.mean(np.log(p[1:]) - np.log(m[1:])))
        ax.loglog(f[1:], m[1:], lw=1.2, label=f"fit: first order, {r['bandwidth_hz']:.0f} Hz" if r["bandwidth_hz"]
                  else "fit: white (no low-pass)")
        ax.set_xlabel("Hz")
        ax.set_ylabel("N^2/Hz")
        ax.set_title("F/T noise spectrum at rest")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
        paths.append(atomic_savefig(fig, out_dir / "sensor_psd.png"))
        plt.close(fig)
    if ident.servo is not None:
        sv = ident.servo
        fig, axs = plt.subplots(2, 1, figsize=(8, 6))
        g = sv["grid"] - sv["grid"][0]
        j = 0
        axs[0].plot(g, (sv["c"][:, j] - sv["c"][0, j]) * 1e3, lw=0.7, label="commanded")
        axs[0].plot(g, (sv["q"][:, j] - sv["c"][0, j]) * 1e3, lw=0.7, label="measured")
        axs[0].plot(g, (sv["q_model"][:, j] - sv["c"][0, j]) * 1e3, lw=0.7, ls="--", label="identified model")
        axs[0].set_xlabel("s")
        axs[0].set_ylabel("joint 1 (mrad)")
        axs[0].legend(fontsize=8)
        axs[0].grid(alpha=0.3)
        for jj in range(sv["H"].shape[1]):
            axs[1].semilogx(sv["f"], 20 * np.log10(np.abs(sv["H"][:, jj])), lw=0.7, color=f"C{jj}")
            axs[1].semilogx(sv["f"], 20 * np.log10(np.abs(sv["H_model"][:, jj])), lw=0.7, ls="--", color=f"C{jj}")
        axs[1].axhline(-3, color="k", lw=0.5)
        axs[1].set_xlabel("Hz")
        axs[1].set_ylabel("|actual / commanded| (dB)")
        axs[1].set_title("measured (solid) and identified model (dashed), each joint")
        axs[1].grid(alpha=0.3, which="both")
        fig.tight_layout()
        paths.append(atomic_savefig(fig, out_dir / "servo_fit.png"))
        plt.close(fig)
    if ident.touch is not None:
        tc = ident.touch
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(tc["depth"] * 1e3, tc["force"], ".", ms=1.5, label="measured")
        if math.isfinite(tc["k"]):
            d = np.linspace(tc["d0"], float(np.max(tc["depth"])), 50)
            ax.plot(d * 1e3, tc["k"] * (d - tc["d0"]), lw=1.2, label=f"fit: {tc['k']:.0f} N/m")
        ax.axvline(tc["h0"] * 1e3, color="k", lw=0.5, ls=":", label="nominal surface")
        ax.set_xlabel("TCP depth along the tool axis from the start (mm)")
        ax.set_ylabel("contact force (N)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(atomic_savefig(fig, out_dir / "touch_fit.png"))
        plt.close(fig)
    return paths


def _tool_plot(out_dir: Path, ps: dict, plt) -> Path:
    """Measured mean reading per pose against the fitted model's, each axis."""
    from cfpc_mj.outputs import atomic_savefig
    from cfpc_mj.robot.estimator import GravityCompensator, ToolParams

    comp = GravityCompensator(ToolParams(mass=ps["mass"], com=tuple(ps["com"])))
    model = np.array([np.asarray(ps["bias"]) - comp.gravity_wrench(np.ascontiguousarray(R)) for R in ps["R_ws"]])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    x = np.arange(len(ps["names"]))
    for ax, sl, unit in ((axes[0], slice(0, 3), "N"), (axes[1], slice(3, 6), "N m")):
        for j, lab in zip(range(sl.start, sl.stop), ("x", "y", "z"), strict=True):
            ax.plot(x, ps["mean_wrench"][:, j], "o", label=f"{'F' if unit == 'N' else 'T'}{lab} measured")
            ax.plot(x, model[:, j], "k_", ms=14)
        ax.set_xticks(x, ps["names"], rotation=20)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("force per pose (bars: fit)")
    axes[1].set_title("torque per pose (bars: fit)")
    fig.tight_layout()
    path = atomic_savefig(fig, out_dir / "tool_fit.png")
    plt.close(fig)
    return path


def _fmt(x: float, nd: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}g}"


def tool_md(ps: dict, scn: Scenario, plot: bool) -> list[str]:
    """identify.md's section on the tool's load (the poses phase)."""
    from cfpc_mj.robot.estimator import tool_params_for

    nominal = tool_params_for(scn.grinder.tool_mass, scn.grinder.tool_com)
    rows = [("mass (kg)", ps["mass"], ps["mass_se"], nominal.mass, 1.0)]
    rows += [(f"centre of mass {a} (mm)", c, se, cn, 1e3)
             for a, c, se, cn in zip("xyz", ps["com"], ps["com_se"], nominal.com, strict=True)]
    L = ["## Tool load (gravity compensation)", "",
         f"{ps['n_poses']} poses ({', '.join(ps['names'])}); the mean raw reading at each against "
         "reading = bias - [m g; c x m g] (sensor frame). Residual rms "
         f"{_fmt(ps['rms_force'], 2)} N, {_fmt(ps['rms_torque'], 2)} N m; the poses' design "
         f"{ps['cond']:.2f} of its best (a small number: gravity barely turned).", "",
         "| figure | identified | ±1σ | confidence | the scenario's tool |", "|---|---|---|---|---|"]
    for name, v, se, vn, k in rows:
        rel = se / max(abs(v), 0.005 if k == 1e3 else 1e-9)  # a centre of mass near 0: against 5 mm
        L.append(f"| {name} | {_fmt(v * k, 4)} | {_fmt(se * k, 2)} | {fit.confidence(rel)} | {_fmt(vn * k, 4)} |")
    L += ["", "Bias at the poses (N, N m): " + ", ".join(_fmt(b, 3) for b in ps["bias"]) + ".", ""]
    if plot:
        L += ["![tool fit](tool_fit.png)", ""]
    return L


def report_md(out: Outcome, plan: Plan, cfg: IdentifyConfig, scn: Scenario, ident: Identified | None,
              plots: list[Path]) -> str:
    L = ["# Identified world", "",
         f"Status: **{out.status}**{' (' + out.reason + ')' if out.reason else ''}; phases complete: "
         f"{', '.join(out.complete) or 'none'}. Scenario `{scn.name}`, control rate {1 / plan.dt:g} Hz.", "",
         "## Plan", ""] + [f"- {ln}" for ln in plan_text(plan, cfg, scn)] + [""]
    if ident is None:
        return "\n".join(L + ["Nothing complete enough to fit."]) + "\n"
    names = {p.name for p in plots}
    if ident.rest is not None:
        r = ident.rest
        bw_text = f"{r['bandwidth_hz']:.0f} Hz" if r["bandwidth_hz"] else "none seen (white to Nyquist)"
        L += ["## Sensor at rest", "",
              f"{r['duration_s']:.1f} s, {r['n_samples']} sensor samples; sample rate {r['sample_rate_hz']:.1f} Hz; "
              f"bandwidth from the noise spectrum: "
              f"{bw_text} "
              f"(fit rms {_fmt(r['psd_fit_rms'])} in log PSD; confidence "
              f"{'medium' if r['bandwidth_hz'] and r['bandwidth_hz'] < 0.3 * r['sample_rate_hz'] else 'low'}).", "",
              "| axis | noise std | confidence (±1σ) | resolution | bias (tool weight removed) | drift slope (/s) | "
              "random walk (/√s) |", "|---|---|---|---|---|---|---|"]
        axis_names = ("Fx N", "Fy N", "Fz N", "Tx N m", "Ty N m", "Tz N m")
        # independent samples for a variance: a first-order low-pass (pole rho) leaves (1 - rho^2) / (1 + rho^2)
        rho = math.exp(-2 * math.pi * r["bandwidth_hz"] / r["sample_rate_hz"]) if r["bandwidth_hz"] else 0.0
        corr = (1 + rho ** 2) / (1 - rho ** 2)
        for j, (nm, ax) in enumerate(zip(axis_names, r["axes"], strict=True)):
            n_eff = max(r["n_samples"] / corr, 2)
            se = ax["noise"] / math.sqrt(2 * n_eff)
            slope_sig = abs(ax["slope"]) > 3 * ax["slope_se"]
            conf = fit.confidence(se / max(ax["noise"], 1e-12))
            L.append(f"| {nm} | {_fmt(ax['noise'])} | {conf} (±{_fmt(se, 2)}) | "
                     f"{_fmt(ax['quant'])} ({ax['quant_consistency']:.0%} of changes whole steps) | "
                     f"{_fmt(r['bias'][j])} | {_fmt(ax['slope'])} ± {_fmt(ax['slope_se'], 2)}"
                     f"{'' if slope_sig else ' (not significant)'} | {_fmt(ax['walk'])} (low) |")
        if "sensor_psd.png" in names:
            L += ["", "![noise spectrum](sensor_psd.png)"]
        nf = float(np.mean([r["axes"][j]["noise"] for j in range(3)]))
        L += ["", "Against the built-in sensor profiles (force noise std): " + ", ".join(
            f"{k} {v['noise_force']:g} N" for k, v in SENSOR_PROFILES.items()) +
            f"; measured {nf:.3g} N, nearest `{nearest_sensor(nf)}`.", ""]
    if ident.poses is not None:
        L += tool_md(ident.poses, scn, "tool_fit.png" in names)
    if ident.servo is not None:
        sv = ident.servo
        sf = sv["fit"]
        L += ["## Servo response", "",
              "| joint | delay (ms) | spread over steps (ms) | bandwidth -3 dB (Hz) | model fit alone: T, tau (ms) |",
              "|---|---|---|---|---|"]
        for j in range(sv["delay_s"].shape[1]):
            d = sv["delay_s"][:, j] * 1e3
            L.append(f"| {j + 1} | {_fmt(float(np.nanmedian(d)))} | {_fmt(float(np.nanmax(d) - np.nanmin(d)), 2)} | "
                     f"{_fmt(float(sv['bandwidth_joint_hz'][j]))} | {sf.per_joint[j][0] * 1e3:.1f}, "
                     f"{sf.per_joint[j][1] * 1e3:.1f} |")
        dm = float(np.nanmean(sv["delay_joint_s"])) * 1e3
        bm = float(np.nanmean(sv["bandwidth_joint_hz"]))
        L += ["", f"Mean delay {dm:.1f} ms (half of a step; confidence "
              f"{fit.confidence(float(np.nanstd(sv['delay_joint_s'])) * 1e3 / max(dm, 1e-9))}), "
              f"mean bandwidth {bm:.1f} Hz "
              f"(confidence {fit.confidence(float(np.nanstd(sv['bandwidth_joint_hz'])) / max(bm, 1e-9))}).", "",
              f"ur-servoj model on the simulated ideal arm: transport delay **{sf.delay_s * 1e3:.1f} ms** "
              f"(±{sf.delay_sigma * 1e3:.1f} over joints), smoothing tau **{sf.tau_s * 1e3:.1f} ms** "
              f"(±{sf.tau_sigma * 1e3:.1f}); residual {sf.rel_rms:.1%} of the signal "
              f"(confidence {fit.confidence(sf.rel_rms)}).", ""]
        if "servo_fit.png" in names:
            L += ["![servo fit](servo_fit.png)", ""]
        if ident.profile_figures:
            pf = ident.profile_figures
            L += ["The identified robot profile, measured as the built-in profiles are (cfpc_mj.analysis."
                  "servo_response, home pose, one-tick convention):", "",
                  "| profile | delay (ms) | bandwidth (Hz) |", "|---|---|---|",
                  f"| **identified** | {pf['delay_ms']:.1f} | {pf['bandwidth_hz']:.1f} |"]
            L += [f"| {k} | {v.delay_ms:g} | {v.bandwidth_hz:g} |" for k, v in ROBOT_PROFILE_INFO.items()]
            L.append("")
    if ident.touch is not None:
        tc = ident.touch
        L += ["## Touch", "",
              f"Stop: {tc['stop_reason']}. Contact stiffness **{_fmt(tc['k'], 4)} N/m** ± {_fmt(tc['k_se'], 2)} "
              f"(confidence {fit.confidence(tc['k_se'] / abs(tc['k'])) if math.isfinite(tc['k']) else 'n/a'}; "
              f"{tc['n']} "
              f"samples in contact); surface {_fmt(tc['surface_offset'] * 1e3)} mm from the nominal "
              f"along its normal (± {_fmt(tc['d0_se'] * 1e3, 2)} mm; scenario `{scn.name}` says "
              f"{scn.surface.offset * 1e3:g} mm, k_e {scn.surface.k_e:g} N/m).", ""]
        if "touch_fit.png" in names:
            L += ["![touch fit](touch_fit.png)", ""]
    if ident.world:
        L += ["## world.yaml", "", "```yaml", *world_yaml(ident, out, scn).splitlines(), "```", ""]
        if "robot" in ident.world:
            L += [f"Its `lookahead_time` / `gain` are what identify sent to the robot "
                  f"({scn.robot.lookahead_time:g} s, {scn.robot.gain:g}): a run over RTDE in this world sends "
                  "the same; `servo_tau` is the smoothing measured with them, which the simulation uses.", ""]
        L += [f"Built-in robot profiles for comparison: {', '.join(ROBOT_PROFILES)}.", ""]
    if ident.notes:
        L += ["## Notes", ""] + [f"- {n}" for n in ident.notes] + [""]
    return "\n".join(L) + "\n"


__all__ = ["IdentifyConfig", "IdentifyError", "Identified", "Outcome", "Plan", "analyse", "check_plan",
           "make_plan", "plan_text", "run_procedure", "start_pose", "summary", "write_outputs"]
