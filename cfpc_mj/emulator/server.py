"""Loopback UR controller emulator: RTDE (30004), dashboard (29999) and script (30003) servers in front of
the MuJoCo simulation of the arm touching the scenario's surface.

It exists so that the real `ur_rtde` client code path (the RTDE backend, unchanged) runs over real
sockets against a simulated robot. Run it as a SEPARATE PROCESS (`python -m cfpc_mj.emulator.server` or
`cfpc-bench emulate`): ur_rtde's Python constructors hold the GIL while they wait for the peer, so an
emulator thread inside the client's process would deadlock.

What is emulated, and the seam where it stops (see README "RTDE emulator"):
- the RTDE protocol v2 in full (version, controller version, output/input recipes with UR's types,
  start/pause, data packages at the requested rate);
- the dashboard lines ur_rtde asks for; the script port swallows the uploaded control script;
- NOT URScript: the uploaded script is never interpreted. Instead `ScriptEmulator` acts out what
  ur_rtde 1.6.5's `rtde_control.script` does with the registers (command code in
  input_int_register_0, state in output_int_register_0). Implemented: servoJ (11), servoStop (16),
  zeroFtSensor (8), stopScript (255), clear (0), and UR's force mode: forceMode (6, real-time),
  forceModeStop (7), forceModeSetDamping (20), forceModeSetGainScaling (21). Every other command code
  is acknowledged as done without doing anything, so a client never sits in its 300 s wait.
- servoJ's lookahead and gain are not modelled: the target goes through the scenario's (or `--world`'s) servo
  model of SimBackend (`robot:`; the shipped scenarios: none, straight to the arm's joint PD servos).
- `--world FILE` (a world file, cfpc_mj.scene.scenario.load_world): the simulated cell runs in that world's
  `robot:`, `sensor:` and part stiffness instead of the scenario's: a hidden world for `cfpc-bench identify`.
- Force mode runs on the simulated control box of the arm's SimBackend (cfpc_mj.backends.control_box,
  the same model as `--backend sim`): command 6 reads the registers as ur_rtde 1.6.5's script lays them
  out (int 1 type, int 2-7 selection, float 0-5 task frame, 6-11 wrench, 12-17 limits, after the
  register offset) with the damping and gain scaling last set by 20/21 (the script's start-up values
  0.025 and 0.5 until then; CB3 has no gain scaling: 1); servoJ keeps streaming the motion under it.
  7 ends force mode (the arm returns to the last servoJ target, as the robot's servo does after
  end_force_mode and stopl(10)); 8 also zeroes the box's own wrench. A spec URScript would reject (NaN,
  a range) stops the program, as a URScript runtime error does.
- Protective stop: a non-compliant axis beyond its deviation limit (the box's check) holds the arm where
  it is, ends force mode and pauses the program (runtime_state 4), with safety_status_bits bits 2 and 10
  set and safety_mode/safety_status 3 (PROTECTIVE_STOP), which ur_rtde's sendCommand sees: every later
  command returns False. The dashboard's `unlock protective stop` clears it; so does uploading a new
  control script (an emulator convenience: a real robot must be unlocked first).

Frames and units: world = robot base frame; m, rad, s, N, N m. `ft_raw_wrench` is the simulated sensor
reading in the sensor frame (bias, tool weight and noise included). `actual_TCP_force` is that reading
with the payload's weight removed (the grinder's 1.35 kg at its CoG, as a robot's payload setting does),
minus the same at the last zeroFtSensor, in the base frame with torques about the TCP.
The variable table (names, types, versions, limits) is `variables.csv`; values are `signals.py`.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cfpc_mj.api import ForceModeSpec
from cfpc_mj.backends.base import ProtectiveStop
from cfpc_mj.robot.estimator import GravityCompensator, ToolParams
from cfpc_mj.rtde import protocol as P
from cfpc_mj.rtde import signals, variables
from cfpc_mj.rtde.realtime import FifoScheduling, check_priority
from cfpc_mj.rtde.signals import IOState

RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003

# output_int_register_0 values of ur_rtde's control script.
STATE_READY = 1
STATE_DONE = 2
# runtime_state values.
RUNTIME_STOPPED = 1
RUNTIME_PLAYING = 2
RUNTIME_PAUSED = 4

CMD_CLEAR = 0
CMD_FORCE_MODE = 6
CMD_FORCE_MODE_STOP = 7
CMD_ZERO_FT = 8
CMD_SERVOJ = 11
CMD_SERVO_STOP = 16
CMD_FORCE_MODE_DAMPING = 20
CMD_FORCE_MODE_GAIN = 21
CMD_STOP_SCRIPT = 255
#: Damping and gain scaling ur_rtde 1.6.5's script sets when it starts (e-Series; CB3 has no gain scaling).
SCRIPT_START_DAMPING, SCRIPT_START_GAIN = 0.025, 0.5
#: Commands ur_rtde 1.6.5 treats as realtime (no handshake: the script processes them and stays ready).
REALTIME_CMDS = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})


def _pace(deadline: float, resync_after: float = 0.05) -> float:
    """Sleep until `deadline` (time.monotonic s); returns the next loop's base time. Late by less
    than `resync_after` (s), the next loop runs at once (catching up); later than that, the schedule
    restarts from now instead of bursting."""
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    elif delay < -resync_after:
        return time.monotonic()
    return deadline


# --------------------------------------------------------------------------------------------------
# The simulated arm
# --------------------------------------------------------------------------------------------------

@dataclass
class ArmState:
    """One physics sample. t (s), q (rad), qd (rad/s), q_target (rad), tcp_pose [x y z rx ry rz]
    (m, axis-angle rad; base frame), wrench_raw (N, N m; sensor frame), R_ws (base <- sensor).
    Optional (zeros if a model does not give them): tcp_speed [v; w] (m/s, rad/s; base), p_ws sensor
    origin (m; base), tau joint torques of the actuators (N m), elbow_pos (m) / elbow_vel (m/s) of the
    elbow joint (base), tcp_offset [x y z rx ry rz] of the TCP in the sensor (flange) frame."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    q_target: np.ndarray
    tcp_pose: np.ndarray
    wrench_raw: np.ndarray
    R_ws: np.ndarray
    tcp_speed: np.ndarray = field(default_factory=lambda: np.zeros(6))
    p_ws: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tau: np.ndarray = field(default_factory=lambda: np.zeros(6))
    elbow_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    elbow_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tcp_offset: np.ndarray = field(default_factory=lambda: np.zeros(6))


class RobotModel(Protocol):
    """What the emulator needs from a simulation: joint targets in, state out, fixed time step.

    Optional (the emulator checks with getattr): `force_mode(spec)`, `end_force_mode()` and
    `zero_ft_sensor()` of a control box that runs UR's force mode (SimArm forwards them to its
    SimBackend); `step()` then raises ProtectiveStop when the box protective-stops."""

    dt: float  #: s per `step`

    def reset(self, q0: np.ndarray) -> None: ...
    def set_target(self, q: np.ndarray) -> None: ...
    def step(self) -> None: ...
    def state(self) -> ArmState: ...


class SimArm:
    """RobotModel on the project's SimBackend (MuJoCo cell of a scenario)."""

    def __init__(self, scenario_name: str = "plane", seed: int = 0, world: str | None = None) -> None:
        import mujoco

        from cfpc_mj.backends.sim import SimBackend
        from cfpc_mj.scene import model as scene_model
        from cfpc_mj.scene.scenario import apply_world, load_scenario

        self._mujoco = mujoco
        self.scenario = load_scenario(scenario_name)
        if world is not None:  # a hidden world: its robot (servo model), sensor and part stiffness
            self.scenario = apply_world(self.scenario, world)
        self.sim = SimBackend(self.scenario, seed=seed)
        self.dt = self.sim.control_dt
        pre = scene_model.robot_prefix(self.scenario.robot.arm)  # the scenario's arm (ur5e, ur10e)
        m = self.sim.model
        self._tcp = m.site(pre + scene_model.TCP_SITE).id
        self._ft = m.site(pre + scene_model.FT_SITE).id
        self._elbow = m.body(pre + "forearm_link").id
        self._dofs = np.asarray(self.sim._dadr)
        self._tcp_offset: np.ndarray | None = None
        self._last = None

    def reset(self, q0: np.ndarray) -> None:
        self._last = self.sim.reset(np.asarray(q0, dtype=float))

    def set_target(self, q: np.ndarray) -> None:
        self.sim.command(np.asarray(q, dtype=float))

    def step(self) -> None:
        self.sim.step()  # raises ProtectiveStop (force mode: a deviation limit); the sample is then the last one
        self._last = self.sim.read()

    # -- UR force mode on the simulated control box (the SimBackend's, as `--backend sim` runs it) -------
    def force_mode(self, spec: ForceModeSpec) -> None:
        """force_mode(...) re-issued: the box regulates from its next cycle; set_target is then the motion."""
        self.sim.force_mode(spec)

    def end_force_mode(self) -> None:
        """end_force_mode(): the offset is dropped, the servo returns the arm to the motion target."""
        self.sim.end_force_mode()

    def zero_ft_sensor(self) -> None:
        """zero_ftsensor(): the box's own TCP wrench reads zero from now."""
        self.sim.zero_ft_sensor()

    def state(self) -> ArmState:
        d = self.sim.data
        r = self._last if self._last is not None else self.sim.read()
        R_tcp = d.site_xmat[self._tcp].reshape(3, 3)
        quat = np.empty(4)
        self._mujoco.mju_mat2Quat(quat, R_tcp.ravel())
        rotvec = np.empty(3)
        self._mujoco.mju_quat2Vel(rotvec, quat, 1.0)
        arm_act = getattr(self.sim, "_arm_act", slice(0, 6))  # the cell may have more actuators (spindle)
        mj, m = self._mujoco, self.sim.model
        v_tcp, v_elb = np.empty(6), np.empty(6)  # [angular; linear], world-aligned
        mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_SITE, self._tcp, v_tcp, 0)
        mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_BODY, self._elbow, v_elb, 0)
        R_ws = d.site_xmat[self._ft].reshape(3, 3).copy()
        p_ws = d.site_xpos[self._ft].copy()
        if self._tcp_offset is None:  # both sites sit on the tool body: the offset is constant
            rel, rel_rv = np.empty(4), np.empty(3)
            mj.mju_mat2Quat(rel, (R_ws.T @ R_tcp).ravel())
            mj.mju_quat2Vel(rel_rv, rel, 1.0)
            self._tcp_offset = np.concatenate([R_ws.T @ (d.site_xpos[self._tcp] - p_ws), rel_rv])
        return ArmState(t=float(d.time), q=r.q, qd=r.qd, q_target=d.ctrl[arm_act].copy(),
                        tcp_pose=np.concatenate([d.site_xpos[self._tcp], rotvec]),
                        wrench_raw=r.wrench, R_ws=R_ws,
                        tcp_speed=np.concatenate([v_tcp[3:], v_tcp[:3]]), p_ws=p_ws,
                        tau=d.qfrc_actuator[self._dofs].copy(), elbow_pos=d.xpos[self._elbow].copy(),
                        elbow_vel=v_elb[3:].copy(),
                        tcp_offset=self._tcp_offset)


# --------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------
@dataclass
class Faults:
    """Fault injection; every time is in s after the first servoJ (the start of motion).

    drop_after: close every connection and stop listening (the link is lost).
    late_after/late_gap: stop streaming data packages for late_gap s (stays under ur_rtde's 2.5 s).
    spike_after/spike_force/spike_duration: add spike_force (N) along the sensor z axis to the wrench.
    silent: accept TCP connections on all ports and never answer (a port that hangs ur_rtde).
    stall_setup: answer the version requests and the dashboard, then never answer a recipe setup
    (passes a client's port probe, then hangs ur_rtde's constructor).
    """

    drop_after: float | None = None
    late_after: float | None = None
    late_gap: float = 0.3
    spike_after: float | None = None
    spike_force: float = 300.0
    spike_duration: float = 0.2
    silent: bool = False
    stall_setup: bool = False


@dataclass
class EmulatorConfig:
    """host: loopback address to bind (127.x.y.z only). version: controller version reported by `v`
    (5.15 -> e-Series, 500 Hz default; 3.x -> CB3, 125 Hz). q0: start joint angles (rad).
    lifetime: exit after this many s (None: run until SIGTERM/SIGINT) so a stuck test cannot leak it.
    log_recipes: echo every recipe a client sets up (`RECIPE O|I id freq names`).
    world: a world file (cfpc_mj.scene.scenario.load_world: `robot:`, `sensor:`, `surface:` k_e) the
    simulated arm runs in instead of the scenario's own (`--world`: a hidden world for `identify`).
    rt_priority: run the whole emulator (physics, data stream, servers) under SCHED_FIFO at this priority (1-99):
    a real control box is a computer of its own, and this one shares the machine with its client and whatever
    else runs; on a busy machine a time-shared physics thread falls behind and catches up in bursts, which
    the client reads as extra delay (cfpc_mj.rtde.realtime). None: normal scheduling."""

    host: str = "127.0.0.1"
    version: tuple[int, int, int, int] = (5, 15, 0, 11)
    scenario: str = "plane"
    world: str | None = None
    q0: tuple[float, ...] | None = None
    serial: str = "20235500001"
    lifetime: float | None = None
    log_recipes: bool = False
    rt_priority: int | None = None
    faults: Faults = field(default_factory=Faults)
    ports: tuple[int, int, int] = (RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT)


# --------------------------------------------------------------------------------------------------
# Controller state shared by all sessions, and the script's register protocol
# --------------------------------------------------------------------------------------------------
class Controller:
    """The emulated controller: physics loop, registers, runtime state. Thread-safe via `lock`."""

    def __init__(self, arm: RobotModel, cfg: EmulatorConfig) -> None:
        self.arm = arm
        self.cfg = cfg
        self.lock = threading.RLock()
        self.runtime_state = RUNTIME_STOPPED  # so that ur_rtde uploads its script (no stop-first path)
        self.io = IOState()
        self.in_int, self.in_double = self.io.in_int, self.io.in_double  # the script's view
        self.out_int, self.out_double = self.io.out_int, self.io.out_double
        self.reg_offset = 0
        # Payload model the robot compensates (the shipped grinder): mass kg, CoG m in the flange frame.
        self.payload = GravityCompensator(ToolParams())
        self.ft_zero = np.zeros(6)  # payload-compensated sensor reading at the last zeroFtSensor
        self.target_qd = np.zeros(6)
        self.target_qdd = np.zeros(6)
        self._kin = None
        self._tcp_cache: tuple[tuple[bytes, bytes], tuple[np.ndarray, np.ndarray]] | None = None
        self.t_motion: float | None = None  # arm time of the first servoJ
        self.log: list[str] = []
        #: called with each force-mode / safety event as it happens (the Emulator prints "EVENT ...")
        self.echo: Callable[[str], None] = lambda s: None
        self.state = arm.state()
        self.stop = threading.Event()
        # UR force mode (commands 6, 7, 20, 21) and the protective stop
        self.fm_damping, self.fm_gain = self._start_settings()
        self.fm_active = False
        self.fm_commands = 0  #: commands 6 acted out (for the log)
        self.protective: str | None = None  #: why the arm protective-stopped (None: it has not)

    def note(self, msg: str) -> None:
        """An event worth seeing live (force mode, protective stop): logged and echoed."""
        self.log.append(msg)
        self.echo(f"EVENT {msg}")

    def _start_settings(self) -> tuple[float, float]:
        """(damping, gain scaling) once ur_rtde's script has started: it sets 0.025 and 0.5 (SW 3.5+ for
        the damping, 5.0+ for the gain scaling, which CB3 does not have: gain 1)."""
        v = tuple(self.cfg.version[:2])
        return (SCRIPT_START_DAMPING if v >= (3, 5) else 0.005), (SCRIPT_START_GAIN if v >= (5, 0) else 1.0)

    # --- script emulation (what ur_rtde's rtde_control.script does with the registers) ---------
    def program_started(self) -> None:
        with self.lock:
            if self.protective is not None:
                self.note("protective stop cleared by a new program (emulator; a robot must be unlocked first)")
                self.protective = None
            self.runtime_state = RUNTIME_PLAYING
            self.out_int[self.reg_offset] = STATE_READY
            self.fm_damping, self.fm_gain = self._start_settings()
            self.log.append("program started")

    def program_stopped(self) -> None:
        with self.lock:
            self.runtime_state = RUNTIME_STOPPED
            self._hold()

    def _hold(self) -> None:
        """Force mode off (a program that ends takes it with it) and the arm held where it is now."""
        if self.fm_active:
            self.fm_active = False
            end = getattr(self.arm, "end_force_mode", None)
            if end is not None:
                end()
            self.note("force mode off (program stopped or paused: no snap-back, the arm holds where it is)")
        self.arm.set_target(self.state.q)

    def protective_stop(self, reason: str) -> None:
        """The arm protective-stops: it holds where it is, force mode ends, the program pauses, and the
        safety outputs say so (safety_status_bits bit 2, safety_mode 3)."""
        with self.lock:
            self.protective = reason
            self._hold()
            if self.runtime_state == RUNTIME_PLAYING:
                self.runtime_state = RUNTIME_PAUSED
            self.note(f"{reason if reason.startswith('protective stop') else 'protective stop: ' + reason}; "
                      "program paused")

    def unlock_protective_stop(self) -> None:
        with self.lock:
            if self.protective is not None:
                self.protective = None
                self.note("protective stop unlocked (dashboard)")

    def on_inputs(self, values: dict[str, object]) -> None:
        """A client wrote inputs: store them (IOState.apply) and run the script's command dispatch."""
        with self.lock:
            self.io.apply(values)
            if self.runtime_state == RUNTIME_PLAYING and any(n.startswith("input_int_register_") for n in values):
                self._dispatch()

    def _dispatch(self) -> None:
        o = self.reg_offset
        cmd = self.in_int[o]
        d = self.in_double[o:o + 11]
        state = o  # output_int_register index of the state
        if cmd == CMD_SERVOJ:
            if self.t_motion is None:
                self.t_motion = self.state.t
            self.arm.set_target(np.array(d[:6]))  # in force mode: the motion under it
            self.out_int[state] = STATE_READY
        elif cmd == CMD_FORCE_MODE:
            self._force_mode(o)
            if self.runtime_state == RUNTIME_PLAYING:
                self.out_int[state] = STATE_READY
        elif cmd in REALTIME_CMDS:
            self.out_int[state] = STATE_READY  # other realtime commands: accepted, not modelled
        elif cmd == CMD_CLEAR:
            self.out_int[state] = STATE_READY
        elif cmd == CMD_STOP_SCRIPT:
            self.log.append("stopScript")
            self.program_stopped()
        elif self.out_int[state] != STATE_DONE:  # a handshake command runs once until cleared
            if cmd == CMD_SERVO_STOP:
                if not self.fm_active:  # in force mode the motion target stays where it was (servo thread killed)
                    self.arm.set_target(self.state.q)
                self.log.append("servoStop")
            elif cmd == CMD_ZERO_FT:
                self.ft_zero = self._compensated(self.state)
                zero = getattr(self.arm, "zero_ft_sensor", None)
                if zero is not None:
                    zero()  # the control box's own wrench (force mode) too
                self.log.append("zeroFtSensor")
            elif cmd == CMD_FORCE_MODE_STOP:
                # the script: kill the force thread, end_force_mode(), stopl(10); the servo thread keeps
                # its last target, to which the arm returns (snap-back)
                if self.fm_active:
                    self.fm_active = False
                    self.arm.end_force_mode()  # type: ignore[attr-defined]
                self.note("forceModeStop (command 7): end_force_mode, stopl(10)")
            elif cmd in (CMD_FORCE_MODE_DAMPING, CMD_FORCE_MODE_GAIN):
                self._force_mode_setting(cmd, d[0])
            else:
                self.log.append(f"command {cmd} acknowledged, not emulated")
            self.out_int[state] = STATE_DONE

    def _force_mode(self, o: int) -> None:
        """Command 6: the registers as ur_rtde 1.6.5's script reads them (offset o), forwarded to the arm's
        control box with the persisted damping and gain scaling. Called under the lock."""
        fm = getattr(self.arm, "force_mode", None)
        if fm is None:
            if self.fm_commands == 0:
                self.note("forceMode (command 6): this arm model has no control box force mode; ignored")
            self.fm_commands += 1
            return
        ints, d = self.in_int[o + 1:o + 8], self.in_double[o:o + 18]
        try:
            spec = ForceModeSpec(task_frame=d[0:6], selection=tuple(ints[1:7]), wrench=d[6:12], type=ints[0],
                                 limits=d[12:18], damping=self.fm_damping, gain_scaling=self.fm_gain)
            problems = spec.validate()
        except ValueError as exc:
            problems = [str(exc)]
        self.fm_commands += 1
        if problems:  # URScript's force_mode raises: the program stops
            self.note("forceMode (command 6) rejected, program stopped (a URScript runtime error): "
                      + "; ".join(problems))
            self.program_stopped()
            return
        if not self.fm_active:
            self.note(f"forceMode (command 6): force mode on, selection {list(spec.selection)}, wrench "
                      f"{[round(x, 3) for x in spec.wrench]}, type {spec.type}, limits "
                      f"{[round(x, 4) for x in spec.limits]}, damping {spec.damping:g}, gain scaling "
                      f"{spec.gain_scaling:g}")
        self.fm_active = True
        fm(spec)

    def _force_mode_setting(self, cmd: int, value: float) -> None:
        """Commands 20 (force_mode_set_damping) and 21 (force_mode_set_gain_scaling): persisted for the
        next force mode. Out of range (or NaN) is a URScript runtime error: the program stops."""
        name, (lo, hi) = (("damping", (0.0, 1.0)) if cmd == CMD_FORCE_MODE_DAMPING else ("gain scaling", (0.0, 2.0)))
        if cmd == CMD_FORCE_MODE_GAIN and self.cfg.version[0] < 5:
            self.note(f"forceModeSetGainScaling({value:g}) (command 21): no gain scaling on a CB3, ignored")
            return
        if not lo <= value <= hi:
            self.note(f"force_mode_set_{name.replace(' ', '_')}({value}) (command {cmd}) out of [{lo:g}, {hi:g}]: "
                      "program stopped (a URScript runtime error)")
            self.program_stopped()
            return
        if cmd == CMD_FORCE_MODE_DAMPING:
            self.fm_damping = float(value)
        else:
            self.fm_gain = float(value)
        self.note(f"force mode {name} {value:g} (command {cmd})")

    # --- physics ---------------------------------------------------------------------------------
    def motion_time(self) -> float | None:
        """s since the first servoJ (fault clock), None before."""
        return None if self.t_motion is None else self.state.t - self.t_motion

    def run_physics(self) -> None:
        """Step the arm in real time until `stop` is set. Descheduled on a busy machine, it catches up
        (a step costs tens of microseconds) so that the robot's clock, `timestamp`, keeps to real time
        as a controller's does; only after a stall of over 1 s (a stopped process) does it resynchronise
        instead."""
        dt = self.arm.dt
        next_t = time.monotonic()
        while not self.stop.is_set():
            with self.lock:
                try:
                    self.arm.step()
                except ProtectiveStop as exc:  # the control box's own stop (force mode's deviation limit)
                    self.protective_stop(str(exc))
                s = self.arm.state()
                qd_t = (s.q_target - self.state.q_target) / dt
                self.target_qdd = (qd_t - self.target_qd) / dt
                self.target_qd = qd_t
                f = self.cfg.faults
                mt = self.motion_time()
                spiking = f.spike_after is not None and mt is not None and 0 <= mt - f.spike_after < f.spike_duration
                if spiking:
                    s.wrench_raw = s.wrench_raw + np.array([0, 0, f.spike_force, 0, 0, 0])
                self.state = s
            next_t = _pace(next_t + dt, resync_after=1.0)

    # --- outputs -----------------------------------------------------------------------------------
    def _compensated(self, s: ArmState) -> np.ndarray:
        """Sensor reading with the payload's weight removed (sensor frame, torques about the sensor
        origin, the raw sensor's sign): what zeroFtSensor stores and actual_TCP_force is built from."""
        return s.wrench_raw + self.payload.gravity_wrench(s.R_ws)

    def tcp_force(self, s: ArmState) -> np.ndarray:
        """actual_TCP_force (N, N m): payload-compensated, zeroed at the last zeroFtSensor, in the base
        frame, torques about the TCP. Sign: the raw sensor's (see README, not verified on hardware)."""
        w = self._compensated(s) - self.ft_zero
        f, tau_s = s.R_ws @ w[:3], s.R_ws @ w[3:]
        return np.concatenate([f, tau_s + np.cross(s.p_ws - s.tcp_pose[:3], f)])

    def target_tcp(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(target_TCP_pose [m, rad], target_TCP_speed [m/s, rad/s]) at joint target q (rad), qd (rad/s):
        forward kinematics and Jacobian of the same MJCF, cached while the target does not change."""
        key = (np.asarray(q, dtype=float).tobytes(), np.asarray(qd, dtype=float).tobytes())
        if self._tcp_cache is None or self._tcp_cache[0] != key:
            if self._kin is None:
                from cfpc_mj.robot.kinematics import Kinematics

                self._kin = Kinematics()
            qf = np.asarray(q, dtype=float)
            p, R = self._kin.tcp_pose(qf)
            pose = np.concatenate([p, signals.rotvec(R)])
            self._tcp_cache = (key, (pose, self._kin.jacobian(qf) @ np.asarray(qd, dtype=float)))
        return self._tcp_cache[1]

    def values(self, names: tuple[str, ...], types: tuple[str, ...]) -> list[object]:
        """The value of each output of a recipe, for one data package, read under the lock."""
        with self.lock:
            snap = signals.Snapshot(
                arm=self.state, io=self.io, runtime_state=self.runtime_state,
                protective_stop=self.protective is not None,
                tcp_force=lambda: self.tcp_force(self.state), target_qd=self.target_qd,
                target_qdd=self.target_qdd, payload=self.payload.tool.mass,
                payload_cog=np.array(self.payload.tool.com), target_tcp=self.target_tcp)
            return signals.output_values(names, types, snap)


# --------------------------------------------------------------------------------------------------
# Servers
# --------------------------------------------------------------------------------------------------
class _Conn:
    """A client socket with a send lock (replies and the data stream share it)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.lock = threading.Lock()
        self.closed = False

    def send(self, data: bytes) -> None:
        with self.lock:
            self.sock.sendall(data)

    def close(self) -> None:
        self.closed = True
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()


class Emulator:
    """All three servers plus the physics thread; `start()` returns once every port listens."""

    def __init__(self, cfg: EmulatorConfig, arm: RobotModel | None = None,
                 echo: Callable[[str], None] | None = None) -> None:
        if not cfg.host.startswith("127."):
            raise ValueError(f"the emulator binds loopback addresses only (127.x.y.z), got {cfg.host!r}")
        if cfg.version[0] not in variables.MAX_FREQUENCY_HZ or tuple(cfg.version[:3]) < \
                variables.FIRST_RTDE_VERSION[cfg.version[0]]:
            raise ValueError(f"controller version {cfg.version} is neither a CB3 3.4+ nor an e-Series 5.x")
        self.cfg = cfg
        if arm is None:
            arm = SimArm(cfg.scenario, world=cfg.world)
        q0 = np.asarray(cfg.q0, dtype=float) if cfg.q0 is not None else default_q0(arm)
        arm.reset(q0)
        arm.set_target(q0)
        self.ctl = Controller(arm, cfg)
        self.echo = echo or (lambda s: None)
        self.ctl.echo = self.echo
        self._listeners: list[socket.socket] = []
        self._conns: list[_Conn] = []
        self._threads: list[threading.Thread] = []
        self.dropped = threading.Event()

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        handlers = (self._serve_rtde, self._serve_dashboard, self._serve_script)
        for port, handler in zip(self.cfg.ports, handlers, strict=True):
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((self.cfg.host, port))
            ls.listen(8)
            ls.settimeout(0.1)
            self._listeners.append(ls)
            self._spawn(self._accept_loop, ls, handler)
        self._spawn(self.ctl.run_physics)
        self._spawn(self._fault_loop)

    def shutdown(self) -> None:
        self.ctl.stop.set()
        self._close_all()
        for t in self._threads:
            t.join(timeout=1.0)

    def _close_all(self) -> None:
        for ls in self._listeners:
            with contextlib.suppress(OSError):
                ls.close()
        for c in list(self._conns):
            c.close()

    def _spawn(self, fn: Callable[..., None], *args: object) -> None:
        t = threading.Thread(target=fn, args=args, daemon=True)
        t.start()
        self._threads.append(t)

    def _accept_loop(self, ls: socket.socket, handler: Callable[[_Conn], None]) -> None:
        while not self.ctl.stop.is_set() and not self.dropped.is_set():
            try:
                sock, _ = ls.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(None)
            conn = _Conn(sock)
            self._conns.append(conn)
            if self.cfg.faults.silent:
                continue  # hold the connection open and say nothing
            self._spawn(self._guard, handler, conn)

    def _guard(self, handler: Callable[[_Conn], None], conn: _Conn) -> None:
        try:
            handler(conn)
        except (OSError, ValueError, struct.error):
            pass
        finally:
            conn.close()

    def _fault_loop(self) -> None:
        f = self.cfg.faults
        while not self.ctl.stop.wait(0.001):
            mt = self.ctl.motion_time()
            if f.drop_after is not None and mt is not None and mt >= f.drop_after and not self.dropped.is_set():
                self.dropped.set()
                self.echo(f"DROP {time.monotonic():.6f}")
                self._close_all()

    def _late(self) -> bool:
        f = self.cfg.faults
        mt = self.ctl.motion_time()
        return f.late_after is not None and mt is not None and f.late_after <= mt < f.late_after + f.late_gap

    # --- RTDE --------------------------------------------------------------------------------------
    def _serve_rtde(self, conn: _Conn) -> None:
        reader = P.PackageReader()
        inputs: dict[int, P.Recipe] = {}
        output: P.Recipe | None = None
        version = tuple(self.cfg.version)
        freq = variables.max_frequency(version)
        streaming = threading.Event()
        while True:
            data = conn.sock.recv(65536)
            if not data:
                streaming.clear()
                return
            for ptype, payload in reader.feed(data):
                if ptype == P.REQUEST_PROTOCOL_VERSION:
                    (ver,) = struct.unpack(">H", payload[:2])
                    conn.send(P.uint8_reply(ptype, 1 if ver in (1, 2) else 0))
                elif ptype == P.GET_URCONTROL_VERSION:
                    conn.send(P.version_reply(*self.cfg.version))
                elif self.cfg.faults.stall_setup and ptype in (P.CONTROL_PACKAGE_SETUP_OUTPUTS,
                                                               P.CONTROL_PACKAGE_SETUP_INPUTS):
                    continue
                elif ptype == P.CONTROL_PACKAGE_SETUP_OUTPUTS:
                    freq, names = P.parse_setup_outputs(payload)
                    types = [P.output_type(n, version) or "NOT_FOUND" for n in names]
                    # the 2048-byte limit counts the names field as sent (trailing comma included)
                    ok = ("NOT_FOUND" not in types and len(payload) - 8 <= variables.MAX_RECIPE_BYTES
                          and variables.MIN_FREQUENCY_HZ <= freq <= variables.max_frequency(version))
                    output = P.Recipe(1, tuple(names), tuple(types)) if ok else None
                    if self.cfg.log_recipes:
                        self.echo(f"RECIPE O 1 {freq:g} {','.join(names)}")
                    conn.send(P.setup_reply(ptype, 1 if ok else 0, types))
                elif ptype == P.CONTROL_PACKAGE_SETUP_INPUTS:
                    names = P.split_names(payload)
                    types = [P.input_type(n, version) or "NOT_FOUND" for n in names]
                    if "NOT_FOUND" in types or len(payload) > variables.MAX_RECIPE_BYTES:
                        conn.send(P.setup_reply(ptype, 0, types))
                        continue
                    rid = len(inputs) + 1  # ur_rtde hard-codes ids 1, 2, 3 ... in setup order
                    inputs[rid] = P.Recipe(rid, tuple(names), tuple(types))
                    if self.cfg.log_recipes:
                        self.echo(f"RECIPE I {rid} - {','.join(names)}")
                    # the command register of this client's script (FLAG_UPPER_RANGE_REGISTERS: 24); set
                    # again by every client, so one with the flag does not leave it for the next
                    if "input_int_register_24" in names:
                        self.ctl.reg_offset = 24
                    elif "input_int_register_0" in names:
                        self.ctl.reg_offset = 0
                    conn.send(P.setup_reply(ptype, rid, types))
                elif ptype == P.CONTROL_PACKAGE_START:
                    conn.send(P.uint8_reply(ptype, 1 if output is not None else 0))
                    if output is not None and not streaming.is_set():
                        streaming.set()
                        self._spawn(self._stream, conn, output, freq, streaming)
                elif ptype == P.CONTROL_PACKAGE_PAUSE:
                    with conn.lock:  # no data package of this stream after the reply (see _stream)
                        streaming.clear()
                        conn.sock.sendall(P.uint8_reply(ptype, 1))
                    streaming = threading.Event()  # a later start gets a stream of its own
                elif ptype == P.DATA_PACKAGE:
                    recipe = inputs.get(payload[0]) if payload else None
                    if recipe is not None:
                        self.ctl.on_inputs(recipe.unpack(payload))
                elif ptype == P.TEXT_MESSAGE:
                    pass
                else:
                    conn.send(P.text_message(f"unknown package type {ptype}", level=1))

    def _stream(self, conn: _Conn, recipe: P.Recipe, freq: float, streaming: threading.Event) -> None:
        period = 1.0 / freq
        next_t = time.monotonic()
        last_sent, longest = None, 0.0  # the emulator's own lateness (s), logged when the stream ends
        try:
            while streaming.is_set() and not conn.closed and not self.ctl.stop.is_set():
                if not self._late():
                    values = self.ctl.values(recipe.names, recipe.types)
                    try:
                        with conn.lock:  # checked under the lock the pause reply is sent under: a client
                            if not streaming.is_set():  # never gets a package of a paused recipe
                                break
                            conn.sock.sendall(P.pack(P.DATA_PACKAGE, recipe.pack(values)))
                    except OSError:
                        return
                    now = time.monotonic()
                    if last_sent is not None:
                        longest = max(longest, now - last_sent)
                    last_sent = now
                next_t = _pace(next_t + period)
        finally:
            with self.ctl.lock:
                self.ctl.log.append(f"stream at {freq:g} Hz: longest gap between data packages {longest * 1e3:.1f} ms")

    # --- dashboard ---------------------------------------------------------------------------------
    def _serve_dashboard(self, conn: _Conn) -> None:
        conn.send(b"Connected: Universal Robots Dashboard Server\n")
        buf = b""
        major, minor, bugfix, build = self.cfg.version
        while True:
            data = conn.sock.recv(4096)
            if not data:
                return
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                cmd = line.decode(errors="replace").strip()
                conn.send((self._dashboard_reply(cmd, (major, minor, bugfix, build)) + "\n").encode())

    def _dashboard_reply(self, cmd: str, v: tuple[int, int, int, int]) -> str:
        playing = self.ctl.runtime_state == RUNTIME_PLAYING
        stopped = self.ctl.protective is not None
        program = ("PLAYING rtde_control" if playing else
                   "PAUSED rtde_control" if self.ctl.runtime_state == RUNTIME_PAUSED else "STOPPED <unnamed>")
        replies = {
            "PolyscopeVersion": f"URSoftware {v[0]}.{v[1]}.{v[2]}.{v[3]} (emulated)",
            "get serial number": self.cfg.serial,
            "is in remote control": "true",
            "robotmode": "Robotmode: RUNNING",
            "safetystatus": "Safetystatus: PROTECTIVE_STOP" if stopped else "Safetystatus: NORMAL",
            "safetymode": "Safetymode: PROTECTIVE_STOP" if stopped else "Safetymode: NORMAL",
            "programState": program,
            "running": "Program running: true" if playing else "Program running: false",
            "power on": "Powering on", "brake release": "Brake releasing",
            "close popup": "closing popup", "unlock protective stop": "Protective stop releasing",
        }
        if cmd == "stop":
            self.ctl.program_stopped()
            return "Stopped"
        if cmd == "quit":
            return "Disconnected"
        if cmd == "unlock protective stop":
            self.ctl.unlock_protective_stop()
        return replies.get(cmd, f"could not understand: '{cmd}'")

    # --- script port -------------------------------------------------------------------------------
    def _serve_script(self, conn: _Conn) -> None:
        """Swallow scripts; a complete `def ...():` ... `end` program counts as started (not run)."""
        buf = b""
        while True:
            data = conn.sock.recv(1 << 16)
            if not data:
                return
            buf += data
            text = buf.decode(errors="replace")
            if text.lstrip().startswith("def ") and text.rstrip().endswith("end"):
                self.ctl.program_started()
                self.echo(f"SCRIPT {len(buf)} bytes")
                buf = b""


def default_q0(arm: RobotModel) -> np.ndarray:
    """Start pose: the scenario's start pose (above the nominal surface) if the arm knows its
    scenario, else the project's home pose."""
    from cfpc_mj.scene import model as scene_model

    scn = getattr(arm, "scenario", None)
    if scn is None:
        return np.array(scene_model.HOME_Q)
    from cfpc_mj.backends.sim import nominal_surface
    from cfpc_mj.robot.kinematics import kinematics_for
    from cfpc_mj.scene.path import tool_rotation

    nominal = nominal_surface(scn)
    s0, h0 = scn.path.s_start, scn.path.start_height
    # the scenario's own arm (a UR10e cell's start pose is not the UR5e's IK of the same point)
    return kinematics_for(scn).solve_ik(np.array(scene_model.HOME_Q), nominal.point(s0) + h0 * nominal.normal(s0),
                                        tool_rotation(nominal, s0))


# --------------------------------------------------------------------------------------------------
# Command line (also what `cfpc-bench emulate` calls)
# --------------------------------------------------------------------------------------------------
def serve(cfg: EmulatorConfig, echo: Callable[[str], None] = print) -> int:
    """Run an emulator until SIGINT/SIGTERM or cfg.lifetime; prints `READY host` once listening."""
    # The default 5 ms GIL switch interval would let one busy thread delay the 2 ms data stream.
    sys.setswitchinterval(0.0002)
    emu = Emulator(cfg, echo=lambda s: (echo(s), sys.stdout.flush()))
    if cfg.rt_priority is not None:  # before start(): its threads inherit the policy
        echo(f"REALTIME {FifoScheduling(cfg.rt_priority).enter()}")
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        emu.start()
    except OSError as exc:
        echo(f"ERROR cannot listen on {cfg.host} ports {cfg.ports}: {exc}")
        sys.stdout.flush()
        emu.shutdown()
        return 2
    echo(f"READY {cfg.host}")
    sys.stdout.flush()
    done.wait(cfg.lifetime)
    emu.shutdown()
    if emu.ctl.fm_commands:
        emu.ctl.log.append(f"forceMode: {emu.ctl.fm_commands} commands 6 acted out")
    for line in emu.ctl.log:
        echo(f"LOG {line}")
    sys.stdout.flush()
    return 0


def _opt(x: str | None) -> float | None:
    return None if x is None else float(x)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="cfpc-emulate", description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--scenario", default="plane")
    ap.add_argument("--world", default=None, help="world file (robot/sensor/surface k_e) to emulate instead of "
                                                  "the scenario's own: a hidden world for `cfpc-bench identify`")
    ap.add_argument("--version", default="5.15.0.11", help="controller version, e.g. 5.15.0.11 or 3.15.8.0")
    ap.add_argument("--lifetime", type=float, default=None, help="exit after this many s")
    ap.add_argument("--drop-after", default=None)
    ap.add_argument("--late-after", default=None)
    ap.add_argument("--late-gap", type=float, default=0.3)
    ap.add_argument("--spike-after", default=None)
    ap.add_argument("--spike-force", type=float, default=300.0)
    ap.add_argument("--silent", action="store_true")
    ap.add_argument("--stall-setup", action="store_true")
    ap.add_argument("--log-recipes", action="store_true")
    ap.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority (1-99) for the whole emulator")
    a = ap.parse_args(argv)
    parts = [int(x) for x in a.version.split(".")] + [0, 0, 0]
    faults = Faults(drop_after=_opt(a.drop_after), late_after=_opt(a.late_after), late_gap=a.late_gap,
                    spike_after=_opt(a.spike_after), spike_force=a.spike_force, silent=a.silent,
                    stall_setup=a.stall_setup)
    cfg = EmulatorConfig(host=a.host, version=tuple(parts[:4]), scenario=a.scenario,  # type: ignore[arg-type]
                         world=a.world, lifetime=a.lifetime, log_recipes=a.log_recipes, faults=faults,
                         rt_priority=a.rt_priority)
    if cfg.rt_priority is not None:
        try:
            check_priority(cfg.rt_priority)
        except ValueError as exc:
            print(f"ERROR {exc}")
            sys.stdout.flush()
            return 2
    if cfg.world is not None:  # a bad world file: one line, exit 2, before anything listens
        from cfpc_mj.scene.scenario import ScenarioError, apply_world, load_scenario

        try:
            apply_world(load_scenario(cfg.scenario), cfg.world)
        except ScenarioError as exc:
            print(f"ERROR {exc}")
            sys.stdout.flush()
            return 2
    return serve(cfg)


if __name__ == "__main__":
    sys.exit(main())
