"""A real UR (CB3 or e-Series) behind the Backend interface, through ur_rtde 1.6.5.

Reading: `actual_q`, `actual_qd`, `timestamp` and the wrench from RTDEReceiveInterface; commands:
`servoJ` at the control rate, paced by `initPeriod`/`waitPeriod` of RTDEControlInterface.
Units and frames: rad, rad/s, s (robot clock since reset), N and N m. World = robot base frame.
`Reading.wrench` keeps the raw-sensor convention of base.py (sensor frame, bias and tool weight in it):
- wrench_source "ft_raw": e-Series `ft_raw_wrench`, as is.
- wrench_source "tcp_force": `actual_TCP_force` (base frame, torques about the TCP, zeroed and
  payload-compensated by the robot) with its torques moved to the sensor origin, rotated into the
  sensor frame and the tool weight added back, so the same estimator applies.

Never hang: ur_rtde's constructors block without a timeout while holding the GIL, so no Python thread
can abandon them. Before ur_rtde sees the host, `probe()` talks to the three ports itself with socket
timeouts (connect, RTDE version handshake, dashboard welcome line, script port) within
`connect_timeout`; a wrong host, a closed port or a silent listener fails there with a clear message.
A peer that passes the probe and then stalls inside ur_rtde's setup cannot be interrupted from inside
this process (the GIL is held), so a small watchdog process (`hard_deadline`) prints the reason and
terminates this one; closing its stdin when the constructors return cancels it.

Safety, checked on every tick: the contact force limit (stop and retract along the tool axis), the
TCP workspace box and the joint speed of each command (stop), a watchdog on stale robot data and on
missed ticks (stop), link loss (stop). Every exit path, Ctrl-C included, goes through `close()`, which
sends servoStop and stopScript when the link is up. A protective or emergency stop the robot reports
(safety_status_bits bit 2 / 7, read every tick) ends the run (`ProtectiveStop`: status 'protective-stop').

UR's force mode (the ForceModeBackend interface of base.py): `force_mode(spec)` re-validates the spec
(NaN, ranges, |force| over the force limit: refused with BackendError, nothing sent), sends
forceModeSetDamping / forceModeSetGainScaling when they differ from what the robot has (they persist
on it), then forceMode every tick; the servoJ that follows is the motion under it. `end_force_mode()`
sends forceModeStop (the robot ends force mode and returns to the last servoJ target). Every exit path
(close(), Ctrl-C, every safety stop) sends forceModeStop before servoStop when force mode is on, and a
force-limit stop leaves force mode before it retracts. While in force mode the robot moves on its own,
so the actual TCP is held to the workspace box and the actual joint speeds to the joint speed limit.
`zero_ft_sensor()` sends zeroFtSensor unless the robot was zeroed at this pose in `reset` and the arm
has not moved since (the pose controllers' wire traffic is unchanged).

Dry run: only the receive interface is opened; the robot cannot move, and never fails for where the
arm is: it reports the arm's distance from the start pose and what a real run would do first, checks
the commands as a chain from the start pose, and never enters force mode (notes, also passed to
`RTDEParams.echo`: the CLI prints them).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from cfpc_mj.backends.base import BackendError, ProtectiveStop, Reading
from cfpc_mj.rtde import protocol as P
from cfpc_mj.rtde.realtime import MAX_PRIORITY, FifoScheduling

if TYPE_CHECKING:  # imported when the backend is built, after the port probe: they take ~2 s to import
    from cfpc_mj.robot.estimator import ToolParams
    from cfpc_mj.robot.kinematics import Kinematics

RTDE_PORT = 30004
DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003

#: What the backend asks the receive interface for (smaller than ur_rtde's 58-name default).
RECEIVE_VARIABLES = ("timestamp", "actual_q", "actual_qd", "actual_TCP_force", "runtime_state",
                     "safety_status_bits")
#: safety_status_bits (UR's RTDE guide): bit 2 is_protective_stopped, bit 7 is_emergency_stopped.
SAFETY_PROTECTIVE_BIT = 1 << 2
SAFETY_EMERGENCY_BIT = 1 << 7


@dataclass(frozen=True)
class RTDESafety:
    """force_limit: |F| of the gravity-compensated contact force that stops the run (N).
    workspace_lo/hi: box the commanded TCP must stay in (m, base frame).
    max_joint_speed: largest commanded joint speed (rad/s, each joint): the change between two
    commands over the robot time between the readings they followed (at least one period, at most
    max_tick), so the reference moving on after a late tick is not read as a jump.
    watchdog_periods: the robot sending no new state for this many control periods, counted while
    this process was running on time, stops the run ("the robot went silent"). Time this process
    itself was not running is not counted against the robot: a poll of ours more than
    `own_late_periods` periods after the previous one (our loop was descheduled), or a thread of ours
    (ur_rtde's receive thread) that waited that long for a CPU while runnable (Linux schedstat: it had
    data to read but was not scheduled), restarts the count.
    own_late_periods: our own delay that excuses the robot (control periods).
    emulator_stale: against `cfpc-bench emulate` (its dashboard version says "(emulated)"), a Python
    process on this machine whose own stream stalls for up to ~60 ms on a loaded 2-core box, the
    silence limit is at least this (s); a real controller keeps `watchdog_periods`.
    max_stale: the robot's last new state older than this (s), however late we were, stops the run.
    max_tick: one control tick of ours longer than this (s) stops the run ("this process stalled":
    the arm held one servoJ target that long). Shorter late ticks are counted (`late_ticks`), not fatal.
    retract_distance (m) / retract_time (s): after a force stop, back off along -tool z.
    move_speed: joint speed of the move to the start pose in `reset` (rad/s).
    stop_deceleration: servoStop deceleration (rad/s^2)."""

    force_limit: float = 120.0
    workspace_lo: tuple[float, float, float] = (-0.9, -0.9, 0.0)
    workspace_hi: tuple[float, float, float] = (0.9, 0.9, 1.0)
    max_joint_speed: float = 1.0
    watchdog_periods: float = 15.0
    own_late_periods: float = 4.0
    emulator_stale: float = 0.15
    max_stale: float = 0.25
    max_tick: float = 0.25
    retract_distance: float = 0.01
    retract_time: float = 0.5
    move_speed: float = 0.25
    stop_deceleration: float = 10.0


@dataclass(frozen=True)
class RTDEParams:
    """host: robot address. control_rate: servoJ rate (Hz; 125 for CB3, 500 for e-Series).
    wrench_source: "ft_raw" | "tcp_force" | "auto" (ft_raw on e-Series 5.9+, else tcp_force).
    tcp_force_sign: +1 if actual_TCP_force has the raw sensor's sign (as the emulator reports it),
    -1 if the robot reports the force on the environment (check on your robot, see README).
    servo_lookahead (s, 0.03-0.2) and servo_gain (100-2000): servoJ smoothing.
    connect_timeout: deadline of the port probe (s; with the CLI's start-up, a wrong host or a silent
    listener is reported within 2 s of the command). hard_deadline: the process is terminated with a
    message if ur_rtde's constructors take longer (s; None disables; the script may take 5 s to start).
    dry_run: stream state, never command motion.
    zero_ft_sensor: call zeroFtSensor at the start pose (zeroes actual_TCP_force on the robot).
    rt_priority: run the control loop under SCHED_FIFO at this priority (1-99; ur_rtde's threads 5 above it) from
    connecting to closing, as ur_rtde's real-time guide advises for a 500 Hz servoJ stream on a shared
    computer; None: normal scheduling. Refused (no privilege), the run goes on at normal priority and its
    events say so (cfpc_mj.rtde.realtime).
    echo: called with each dry-run note as it is made (the CLI prints them on the console)."""

    host: str
    control_rate: float = 500.0
    wrench_source: Literal["ft_raw", "tcp_force", "auto"] = "auto"
    tcp_force_sign: float = 1.0
    servo_lookahead: float = 0.1
    servo_gain: float = 300.0
    connect_timeout: float = 1.2
    hard_deadline: float | None = 10.0
    dry_run: bool = False
    zero_ft_sensor: bool = True
    control_flags: int | None = None
    rt_priority: int | None = None
    safety: RTDESafety = field(default_factory=RTDESafety)
    echo: Callable[[str], None] | None = None


# --------------------------------------------------------------------------------------------------
# Port probe
# --------------------------------------------------------------------------------------------------
def _remaining(deadline: float) -> float:
    left = deadline - time.monotonic()
    if left <= 0:
        raise TimeoutError
    return left


def _connect(host: str, port: int, deadline: float) -> socket.socket:
    what = f"{host}:{port}"
    try:
        return socket.create_connection((host, port), timeout=_remaining(deadline))
    except ConnectionRefusedError:
        raise BackendError(f"nothing is listening on {what} (robot off, wrong address, or the "
                           "controller's RTDE/dashboard interface disabled)") from None
    except TimeoutError:
        raise BackendError(f"no answer from {what}: connecting timed out (wrong host, cable or firewall)") from None
    except OSError as exc:
        raise BackendError(f"cannot reach {what}: {exc.strerror or exc}") from None


def _recv_exact(sock: socket.socket, n: int, deadline: float) -> bytes:
    buf = b""
    while len(buf) < n:
        sock.settimeout(_remaining(deadline))
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("closed by peer")
        buf += chunk
    return buf


def _silent(host: str, port: int, what: str) -> BackendError:
    return BackendError(f"{host}:{port} accepts connections but does not answer {what} in time "
                        "(not a UR controller, or the controller is hung)")


def probe(host: str, timeout: float = 2.0) -> tuple[int, int, int, int]:
    """Check within `timeout` s that host speaks RTDE (30004), the dashboard (29999) and accepts the
    script port (30003), the three ports RTDEControlInterface opens. Returns the controller version
    (major, minor, bugfix, build). Raises BackendError with the reason."""
    deadline = time.monotonic() + timeout
    try:
        with _connect(host, RTDE_PORT, deadline) as s:
            try:
                s.sendall(P.pack(P.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)))
                size, ptype = P.HEADER.unpack(_recv_exact(s, 3, deadline))
                _recv_exact(s, size - 3, deadline)
                if ptype != P.REQUEST_PROTOCOL_VERSION:
                    raise BackendError(f"{host}:{RTDE_PORT} answered the RTDE version request with package "
                                       f"type {ptype}; not a UR controller?")
                s.sendall(P.pack(P.GET_URCONTROL_VERSION))
                size, ptype = P.HEADER.unpack(_recv_exact(s, 3, deadline))
                version = struct.unpack(">IIII", _recv_exact(s, size - 3, deadline)[:16])
            except TimeoutError:
                raise _silent(host, RTDE_PORT, "the RTDE protocol handshake") from None
            except (ConnectionError, struct.error) as exc:
                raise BackendError(f"{host}:{RTDE_PORT} broke off the RTDE handshake ({exc})") from None
        with _connect(host, DASHBOARD_PORT, deadline) as s:
            try:
                s.settimeout(_remaining(deadline))
                if not s.recv(256):
                    raise BackendError(f"{host}:{DASHBOARD_PORT} closed without a dashboard welcome line")
            except TimeoutError:
                raise _silent(host, DASHBOARD_PORT, "with the dashboard welcome line") from None
        with _connect(host, SCRIPT_PORT, deadline):
            pass
    except TimeoutError:
        raise BackendError(f"probing {host} took longer than {timeout:.1f} s") from None
    return version  # type: ignore[return-value]


class _LinkSentinel:
    """An idle dashboard connection of our own, polled (non-blocking) every tick: when the controller
    closes or resets its connections, the kernel reports EOF here at once, so the backend need not
    wait for ur_rtde's receive thread to be scheduled. (A pulled cable closes nothing: that case is
    the stale-data watchdog's.)"""

    def __init__(self, host: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        self.sock = _connect(host, DASHBOARD_PORT, deadline)
        try:
            self.sock.settimeout(_remaining(deadline))
            self.sock.recv(256)  # the welcome line
        except TimeoutError:
            self.close()
            raise _silent(host, DASHBOARD_PORT, "with the dashboard welcome line") from None
        self.software = self._ask(b"PolyscopeVersion\n", min(0.5, max(deadline - time.monotonic(), 0.05)))
        #: `cfpc-bench emulate` (it says so in its version line): a soft-real-time process on this machine
        self.emulated = "(emulated)" in self.software
        self.sock.setblocking(False)

    def _ask(self, line: bytes, timeout: float) -> str:
        """One dashboard query's reply line ('' if none comes within timeout s; never raises)."""
        try:
            self.sock.settimeout(timeout)
            self.sock.sendall(line)
            buf = b""
            while b"\n" not in buf:
                chunk = self.sock.recv(256)
                if not chunk:
                    break
                buf += chunk
            return buf.decode(errors="replace").strip()
        except OSError:
            return ""

    def alive(self) -> bool:
        try:
            data = self.sock.recv(4096)
        except BlockingIOError:
            return True  # nothing to read: still connected
        except OSError:
            return False
        return bool(data)  # b"" is EOF; any unsolicited text is drained and ignored

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


def _thread_ids() -> set[int]:
    """The ids of this process's threads (Linux /proc/self/task; empty elsewhere)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def _runqueue_waits(tids: set[int]) -> dict[int, int]:
    """Per thread of `tids` (of this process), the time it has spent runnable but waiting for a CPU
    (ns, Linux /proc/self/task/TID/schedstat, second field); {} where that is not available. A thread
    blocked in recv() on a silent socket is not runnable: its wait does not grow."""
    waits: dict[int, int] = {}
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                waits[int(tid)] = int(f.read().split()[1])
        except (OSError, ValueError, IndexError):
            continue
    return waits


def _max_wait(before: dict[int, int], after: dict[int, int]) -> float:
    """The longest run-queue wait (s) any thread accumulated between two `_runqueue_waits` snapshots."""
    return max((after[t] - before[t] for t in before.keys() & after.keys()), default=0) * 1e-9


# --------------------------------------------------------------------------------------------------
# Hard deadline on ur_rtde's constructors
# --------------------------------------------------------------------------------------------------
_WATCHDOG_SRC = r"""
import os, select, signal, sys, time
ppid, timeout, msg = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
if select.select([sys.stdin], [], [], timeout)[0]:
    sys.exit(0)  # stdin closed (or written): cancelled
sys.stderr.write(msg + "\n")
sys.stderr.flush()
os.close(2)  # whoever reads the parent's output (a pipe, a test) must not wait for this process too
os.kill(ppid, signal.SIGTERM)
end = time.monotonic() + 1.0
while os.getppid() == ppid and time.monotonic() < end:  # re-parented once the parent is gone
    time.sleep(0.01)
if os.getppid() == ppid:
    os.kill(ppid, signal.SIGKILL)  # a Python SIGTERM handler, if installed, cannot run without the GIL
"""


class _SetupWatchdog:
    """A separate process that terminates this one after `timeout` s unless `cancel()` is called
    first. It is the only thing that can end a constructor blocked in C++ with the GIL held."""

    def __init__(self, timeout: float, message: str) -> None:
        sys.stderr.flush()
        # -I -S: no site packages to import, so it is up in milliseconds even on a loaded machine
        self._proc = subprocess.Popen([sys.executable, "-I", "-S", "-c", _WATCHDOG_SRC, str(os.getpid()),
                                       str(timeout), message], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)

    def cancel(self) -> None:
        with contextlib.suppress(OSError):
            self._proc.stdin.close()  # type: ignore[union-attr]
        try:
            self._proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self._proc.send_signal(signal.SIGKILL)


# --------------------------------------------------------------------------------------------------
# The backend
# --------------------------------------------------------------------------------------------------
class RTDEBackend:
    """Backend on a UR robot via ur_rtde (see module docstring for frames, safety and timeouts)."""

    def __init__(self, params: RTDEParams, kinematics: Kinematics | None = None,
                 tool: ToolParams | None = None) -> None:
        # the port probe first: a wrong host or a silent listener is reported before the slow imports
        version = probe(params.host, params.connect_timeout)
        from cfpc_mj.robot.estimator import GravityCompensator, ToolParams
        from cfpc_mj.robot.kinematics import Kinematics

        self.params = params
        self.safety = params.safety
        self.control_dt = 1.0 / params.control_rate
        self.kin = kinematics or Kinematics()
        self._comp = GravityCompensator(tool or ToolParams())
        self.rtde_r = None
        self.rtde_c = None
        self.status = "connecting"
        self.events: list[str] = []  #: what the safety layer did, for the trace's meta
        self._closed = False
        self._failed: str | None = None  #: latched reason of a safety stop
        self._q_last_cmd: np.ndarray | None = None
        self._t0 = 0.0
        self._last_ts = float("nan")
        self._ts_last_cmd = float("nan")
        self._last_fresh = time.monotonic()
        self._last_poll = self._watch_from = self._last_fresh
        self._last_step = time.monotonic()
        self._period_start = None
        self.max_stale = 0.0  #: longest wait for a new robot sample seen while we ran on time (s)
        self.max_tick = 0.0  #: longest control tick seen (s)
        self.late_ticks = 0  #: ticks of ours longer than watchdog_periods (descheduled), not fatal
        self.late_polls = 0  #: reads of ours more than own_late_periods after the previous one
        self.starved = 0  #: silences excused because a thread of ours waited for a CPU (schedstat)
        self._suspect: tuple[float, dict[int, int]] | None = None  #: (time, run-queue waits) of a silence
        self._rx_tids: set[int] = set()
        # UR force mode
        from cfpc_mj.api import ForceModeSpec

        self._spec_type = ForceModeSpec
        self._fm_on = False  #: force mode entered on the robot (and not left since)
        self._fm_settings: dict[str, float] = {}  #: damping / gain scaling last set on the robot
        self._zeroed_at: np.ndarray | None = None  #: joints where reset() zeroed the robot's sensor
        self._notes: set[str] = set()  #: dry-run notes made once
        self.version = version
        src = params.wrench_source
        if src == "auto":
            src = "ft_raw" if (self.version[0], self.version[1]) >= (5, 9) else "tcp_force"
        self.wrench_source = src
        # before ur_rtde starts its threads: they inherit the policy (and get their own priority below)
        self._rt = FifoScheduling(params.rt_priority) if params.rt_priority is not None else None
        self.scheduling = "normal scheduling"  #: how the loop is scheduled, one line (a refusal says why)
        if self._rt is not None:
            self.scheduling = self._rt.enter()
            self.events.append(self.scheduling)
        self._sentinel = _LinkSentinel(params.host, params.connect_timeout)
        try:
            self._connect()
        except BackendError:
            self._sentinel.close()
            if self._rt is not None:
                self._rt.restore()
            raise
        atexit.register(self.close)

    # --- connection --------------------------------------------------------------------------------
    def _connect(self) -> None:
        import rtde_control
        import rtde_receive

        p = self.params
        variables = list(RECEIVE_VARIABLES) + (["ft_raw_wrench"] if self.wrench_source == "ft_raw" else [])
        guard = _SetupWatchdog(p.hard_deadline, f"cfpc-bench: ur_rtde's connection to {p.host} did not finish "
                               f"within {p.hard_deadline} s (the peer stopped answering during RTDE setup); "
                               "exiting") if p.hard_deadline is not None else None
        try:
            before = _thread_ids()
            # ur_rtde's own real-time priority for its threads, above our loop's (its real-time example's order)
            rt = min(self.rt_priority + 5, MAX_PRIORITY) if self.rt_priority is not None else 0
            self.rtde_r = rtde_receive.RTDEReceiveInterface(p.host, p.control_rate, variables, rt_priority=rt)
            self._rx_tids = _thread_ids() - before  # ur_rtde's receive thread(s): whose CPU wait excuses a silence
            if not self.rtde_r.isConnected():
                raise BackendError(f"{p.host}: RTDE session started but no data arrived (ur_rtde gave up "
                                   "after 2.5 s)")
            if not p.dry_run:
                flags = p.control_flags
                if flags is None:
                    flags = rtde_control.RTDEControlInterface.Flags.FLAG_UPLOAD_SCRIPT
                self.rtde_c = rtde_control.RTDEControlInterface(p.host, p.control_rate, flags, rt_priority=rt)
                if not self.rtde_c.isProgramRunning():
                    raise BackendError(f"{p.host}: the ur_rtde control script is not running")
        except RuntimeError as exc:
            self._disconnect()
            raise BackendError(f"ur_rtde could not connect to {p.host}: {exc}") from None
        except BackendError:
            self._disconnect()
            raise
        finally:
            if guard is not None:
                guard.cancel()
        self.status = "connected"

    def _link_up(self) -> bool:
        if not self._sentinel.alive():
            return False
        r_ok = self.rtde_r is not None and self.rtde_r.isConnected()
        c_ok = self.rtde_c is None or self.rtde_c.isConnected()
        return bool(r_ok and c_ok)

    # --- Backend interface ----------------------------------------------------------------------
    def reset(self, q0: np.ndarray) -> Reading:
        """Move to q0 (rad) at `move_speed` (not in dry run), settle, zero the sensor; t = 0 here."""
        q0 = np.asarray(q0, dtype=float)
        self._last_fresh = self._last_poll = self._watch_from = time.monotonic()
        q = self._q()
        if self.rtde_c is not None:
            self._check_command(q0, q_from=q, dt=None)
            dist = float(np.max(np.abs(q0 - q)))
            self._servo_path(q, q0, max(dist / self.safety.move_speed, 0.2))
            self._servo_path(q0, q0, 0.3)  # settle
            if self.params.zero_ft_sensor:
                if not self._call(self.rtde_c.zeroFtSensor):
                    self._fail("zeroFtSensor was refused by the robot")
                self._zeroed_at = q0.copy()
            time.sleep(3 * self.control_dt)  # the receive session's next samples carry the new zero
        else:
            self._dry_run_report(q0, q)
        self._last_poll = self._watch_from = time.monotonic()  # the move above is not a late poll
        self._t0 = self._timestamp()
        reading = self._read(check_force=False)
        self._comp.zero(reading.wrench, self.kin.sensor_rotation(reading.q))
        # the last command was q0 (the settle); a dry run commanded nothing, and checks the commands as a
        # chain from the start pose, as the real run would send them, wherever the arm is
        self._q_last_cmd = q0.copy()
        self._ts_last_cmd = self._last_ts  # robot time of the reading the last command followed
        self._last_step = time.monotonic()
        self._period_start = self.rtde_c.initPeriod() if self.rtde_c is not None else None
        self.status = "running"
        return reading

    def read(self) -> Reading:
        return self._read(check_force=True)

    # --- UR force mode (ForceModeBackend) -------------------------------------------------------------
    def zero_ft_sensor(self) -> None:
        """zeroFtSensor: the robot's own TCP wrench (what its force mode regulates) reads zero from now.
        Not sent again when reset() zeroed it at this pose and the arm is still there and at rest."""
        if self.rtde_c is None:
            self._note("dry run: zeroFtSensor not sent")
            return
        if self._failed is not None:
            raise BackendError(f"the robot was stopped earlier ({self._failed}); reconnect to continue")
        if self._zeroed_at is not None and not self._fm_on:
            q = self._q()
            qd = np.asarray(self.rtde_r.getActualQd(), dtype=float)
            if float(np.max(np.abs(q - self._zeroed_at))) < 2e-3 and float(np.max(np.abs(qd))) < 1e-2:
                return  # zeroed here, at rest, moments ago
        if not self._call(self.rtde_c.zeroFtSensor):
            self._refused("zeroFtSensor")
        self._zeroed_at = self._q()
        self.events.append("zeroFtSensor")
        time.sleep(3 * self.control_dt)  # the receive session's next samples carry the new zero

    def force_mode(self, spec: object) -> None:
        """forceMode with the spec (re-issued every tick while force mode is to stay on), after
        forceModeSetDamping / forceModeSetGainScaling where they differ from the robot's. A spec that is
        not valid, or asks for more force than the force limit, is refused: BackendError, nothing sent."""
        if self._failed is not None:
            raise BackendError(f"the robot was stopped earlier ({self._failed}); reconnect to continue")
        problems = self._spec_problems(spec)
        if problems:
            self._fail("force mode refused (not sent): " + "; ".join(problems))
        sel = [int(x) for x in spec.selection]  # type: ignore[attr-defined]
        if self.rtde_c is None:
            self._note(f"dry run: force mode not entered (a real run would send forceModeSetDamping("
                       f"{spec.damping:g}), forceModeSetGainScaling({spec.gain_scaling:g}), then forceMode "  # type: ignore[attr-defined]
                       f"every tick: selection {sel}, wrench {_fmt(spec.wrench)}, type {spec.type}, "  # type: ignore[attr-defined]
                       f"limits {_fmt(spec.limits)})")  # type: ignore[attr-defined]
            return
        for key, value, call in (("damping", spec.damping, self.rtde_c.forceModeSetDamping),  # type: ignore[attr-defined]
                                 ("gain scaling", spec.gain_scaling, self.rtde_c.forceModeSetGainScaling)):  # type: ignore[attr-defined]
            if self._fm_settings.get(key) != value:
                if not self._call(call, float(value)):
                    self._refused(f"forceModeSet{key.title().replace(' ', '')}")
                self._fm_settings[key] = value
                self.events.append(f"forceModeSet{key.title().replace(' ', '')}({value:g})")
        entering = not self._fm_on
        self._fm_on = True  # from the first forceMode sent: every exit path sends forceModeStop
        if not self._call(self.rtde_c.forceMode, list(spec.task_frame), sel, list(spec.wrench),  # type: ignore[attr-defined]
                          int(spec.type), list(spec.limits)):  # type: ignore[attr-defined]
            self._refused("forceMode")
        if entering:
            self.events.append(f"forceMode: entered (selection {sel}, wrench {_fmt(spec.wrench)}, type "  # type: ignore[attr-defined]
                               f"{spec.type}, limits {_fmt(spec.limits)})")  # type: ignore[attr-defined]

    def end_force_mode(self) -> None:
        """forceModeStop: the robot leaves force mode and returns to the last servoJ target."""
        if self.rtde_c is None or not self._fm_on:
            return
        self._fm_on = False
        if not self._call(self.rtde_c.forceModeStop):
            self._refused("forceModeStop")
        self.events.append("forceModeStop")

    def _spec_problems(self, spec: object) -> list[str]:
        """What is wrong with a force-mode spec before it may be sent ([] if nothing)."""
        if not isinstance(spec, self._spec_type):
            return [f"a {type(spec).__name__}, not a cfpc_mj.ForceModeSpec"]
        return spec.validate(self.safety.force_limit)

    def _leave_force_mode(self) -> None:
        """forceModeStop if force mode is on and the link is up (for the exit paths; never raises)."""
        if not self._fm_on:
            return
        self._fm_on = False
        if self.rtde_c is None or not self._link_up():
            return
        try:
            ok = self.rtde_c.forceModeStop()
        except Exception:  # noqa: BLE001 - best effort on the way out
            ok = False
        self.events.append("forceModeStop" if ok else "forceModeStop not accepted (the robot's program is not running)")

    def _note(self, msg: str) -> None:
        """A dry-run note: once, into events, and to params.echo."""
        if msg in self._notes:
            return
        self._notes.add(msg)
        self.events.append(msg)
        if self.params.echo is not None:
            self.params.echo(msg)

    def _dry_run_report(self, q0: np.ndarray, q: np.ndarray) -> None:
        """Where the arm is against the start pose, and what a real run would do first (dry run)."""
        dq = float(np.max(np.abs(q0 - q)))
        dp = float(np.linalg.norm(self.kin.tcp_pose(q0)[0] - self.kin.tcp_pose(q)[0]))
        where = "at the start pose" if dq < 1e-3 else "from the start pose, not moved"
        self._note(f"dry run: the arm is {dq:.3f} rad (largest joint) and {dp * 1e3:.1f} mm (TCP) {where}")
        t_move = max(dq / self.safety.move_speed, 0.2)
        zero = ", zero the F/T sensor (zeroFtSensor)" if self.params.zero_ft_sensor else ""
        self._note(f"dry run: a real run would first upload the control script, move the arm to the start pose "
                   f"over {t_move:.1f} s (joints at most {self.safety.move_speed:g} rad/s), hold 0.3 s{zero}, then "
                   f"stream servoJ at {self.params.control_rate:g} Hz")

    @property
    def rt_priority(self) -> int | None:
        """The SCHED_FIFO priority the control loop runs at; None: normal scheduling (not asked for, or refused)."""
        return self._rt.granted_priority if self._rt is not None else None

    @property
    def timing_stats(self) -> dict[str, float | int]:
        """How the run's timing went (for the trace's meta): longest silence of the robot while we ran
        on time and longest tick (ms), our late ticks and polls, silences excused by our own threads
        waiting for a CPU, whether the peer is the emulator, and the SCHED_FIFO priority the loop ran at (None:
        normal scheduling)."""
        return {"max_stale_ms": round(self.max_stale * 1e3, 1), "max_tick_ms": round(self.max_tick * 1e3, 1),
                "late_ticks": self.late_ticks, "late_polls": self.late_polls, "starved": self.starved,
                "emulated": bool(self._sentinel.emulated),
                "rt_priority": self.rt_priority}

    def command(self, q_target: np.ndarray) -> None:
        if self._failed is not None:
            raise BackendError(f"the robot was stopped earlier ({self._failed}); reconnect to continue")
        q = np.asarray(q_target, dtype=float)
        # the joint speed of the targets over the robot time they span: after a late tick (ours or a
        # stalled stream) the reference has moved on by that time, not by one period; at least one
        # period, at most max_tick (longer stalls stop the run anyway)
        span = self._last_ts - self._ts_last_cmd
        span = min(max(span, self.control_dt), self.safety.max_tick) if np.isfinite(span) else self.control_dt
        self._ts_last_cmd = self._last_ts
        self._check_command(q, q_from=self._q_last_cmd, dt=span)
        self._q_last_cmd = q.copy()
        if self.rtde_c is not None:
            self._servo(q)

    def step(self) -> None:
        """Wait for the end of the control period (robot's steady clock), then start the next one."""
        if self.rtde_c is not None and self._period_start is not None:
            self.rtde_c.waitPeriod(self._period_start)
            self._period_start = self.rtde_c.initPeriod()
        else:
            left = self.control_dt - (time.monotonic() - self._last_step)
            if left > 0:
                time.sleep(left)
        now = time.monotonic()
        late = now - self._last_step
        self._last_step = now
        self.max_tick = max(self.max_tick, late)
        if late > self.safety.watchdog_periods * self.control_dt:
            self.late_ticks += 1  # this process was late (descheduled, overloaded machine): not the robot
        if late > self.safety.max_tick:
            self._fail(f"watchdog: this process stalled, a control tick took {late * 1e3:.0f} ms (limit "
                       f"{self.safety.max_tick * 1e3:.0f} ms; the arm held its last target meanwhile); the "
                       "machine is overloaded or the process was suspended")

    def close(self) -> None:
        """servoStop and stopScript if the link is up, then disconnect. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)
        self._stop_motion()
        if self.rtde_c is not None and self._link_up():
            with contextlib.suppress(Exception):
                self.rtde_c.stopScript()
                self.events.append("stopScript")
        self._disconnect()
        if self._rt is not None:
            self._rt.restore()
        if self.status in ("running", "connected"):
            self.status = "closed"

    def __enter__(self) -> RTDEBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals ---------------------------------------------------------------------------------
    def _disconnect(self) -> None:
        self._sentinel.close()
        for iface in (self.rtde_c, self.rtde_r):
            if iface is not None:
                with contextlib.suppress(Exception):
                    iface.disconnect()

    def _stop_motion(self) -> None:
        """forceModeStop (if in force mode), then servoStop, if the link is up."""
        if self.rtde_c is not None and self._link_up():
            self._leave_force_mode()
            with contextlib.suppress(Exception):
                self.rtde_c.servoStop(self.safety.stop_deceleration)
                self.events.append("servoStop")

    def _fail(self, reason: str) -> None:
        """Stop the arm, remember why, raise BackendError (the runner keeps the trace)."""
        self.status = f"stopped: {reason}"
        self._failed = self._failed or reason
        self.events.append(reason)
        self._stop_motion()
        raise BackendError(reason)

    def _check_link(self) -> None:
        if not self._link_up():
            self._fail(f"RTDE link to {self.params.host} lost")

    def _timestamp(self) -> float:
        return float(self.rtde_r.getTimestamp())

    def _q(self) -> np.ndarray:
        return np.asarray(self.rtde_r.getActualQ(), dtype=float)

    def _read(self, check_force: bool) -> Reading:
        self._check_link()
        ts = self._timestamp()
        now = time.monotonic()
        self._check_fresh(ts, now)
        self._check_safety(int(self.rtde_r.getSafetyStatusBits()))
        q = self._q()
        qd = np.asarray(self.rtde_r.getActualQd(), dtype=float)
        if self._fm_on:
            self._check_force_mode_motion(q, qd)
        R_ws = self.kin.sensor_rotation(q)
        wrench = self._wrench(R_ws, q)
        reading = Reading(t=ts - self._t0, q=q, qd=qd, wrench=wrench)
        if check_force:
            f = float(np.linalg.norm(self._comp.compensate(wrench, R_ws)[:3]))
            if f > self.safety.force_limit:
                self._stop_and_retract(q, f)
        return reading

    def _check_fresh(self, ts: float, now: float) -> None:
        """The stale-data watchdog. `ts`: the robot's timestamp of the newest sample (s, robot clock);
        `now`: time.monotonic() of this read (s).

        The robot is blamed only for the time this process was watching on time: a poll that comes
        more than own_late_periods after the previous one means this process (and ur_rtde's receive
        thread with it) was not running, so the count restarts from that poll and the robot gets a
        full window to be heard again. Independently, a last sample older than max_stale stops the run."""
        s = self.safety
        own_late = s.own_late_periods * self.control_dt
        gap = now - self._last_poll
        self._last_poll = now
        if gap > own_late:
            self.late_polls += 1
            self._watch_from, self._suspect = now, None
        if ts != self._last_ts:
            self._last_ts, self._last_fresh, self._suspect = ts, now, None
            return
        silent = now - self._last_fresh  # since the robot's last new sample
        watched = now - max(self._last_fresh, self._watch_from)  # of that, while we ran on time
        limit = s.watchdog_periods * self.control_dt
        if self._sentinel.emulated:
            limit = max(limit, s.emulator_stale)
        if watched > limit / 3 and self._suspect is None:
            self._suspect = (now, _runqueue_waits(self._rx_tids))
        if watched > limit:
            waited = _max_wait(self._suspect[1], _runqueue_waits(self._rx_tids)) if self._suspect else 0.0
            if waited > own_late:  # ur_rtde's receive thread had data to read but was not scheduled
                self.starved += 1
                self._watch_from, self._suspect = now, None
            else:
                self._fail(f"watchdog: the robot sent no new state for {watched * 1e3:.0f} ms while this "
                           f"process ran on time (limit {limit * 1e3:.0f} ms; last sample {silent * 1e3:.0f} ms "
                           "ago)")
        if silent > s.max_stale:
            self._fail(f"watchdog: no new robot state for {silent * 1e3:.0f} ms (limit {s.max_stale * 1e3:.0f} "
                       f"ms; this process was late {self.late_polls} times)")
        self.max_stale = max(self.max_stale, watched)

    def _check_safety(self, bits: int) -> None:
        """A protective (bit 2) or emergency (bit 7) stop the robot reports: the run ends (ProtectiveStop /
        BackendError). The robot has stopped itself, and left force mode: nothing is sent."""
        if not bits & (SAFETY_PROTECTIVE_BIT | SAFETY_EMERGENCY_BIT):
            return
        protective = bool(bits & SAFETY_PROTECTIVE_BIT)
        kind = "protective stop" if protective else "emergency stop"
        why = ("in force mode: a non-compliant axis beyond its deviation limit, or a speed or force over the "
               "robot's own limits; its log says which" if self._fm_on else "its log says why")
        reason = f"{kind}: the robot stopped itself (safety_status_bits {bits:#x}) {why}"
        self._fm_on = False  # the robot's stop ended force mode; its program no longer takes commands
        self.status = f"stopped: {reason}"
        self._failed = self._failed or reason
        self.events.append(reason)
        raise (ProtectiveStop if protective else BackendError)(reason)

    def _refused(self, what: str) -> None:
        """The control interface refused a command: a protective stop the control session saw a moment
        before the receive session (each streams on its own), a lost link, or the script not running."""
        self._check_link()
        deadline = time.monotonic() + max(5 * self.control_dt, 0.02)
        while True:
            self._check_safety(int(self.rtde_r.getSafetyStatusBits()))
            if time.monotonic() > deadline:
                break
            time.sleep(0.001)
        self._fail(f"{what} refused: the control script is not running")

    def _check_force_mode_motion(self, q: np.ndarray, qd: np.ndarray) -> None:
        """In force mode the robot moves the arm itself: hold its actual TCP to the workspace box and its
        actual joint speeds to the joint speed limit."""
        s = self.safety
        speed = float(np.max(np.abs(qd)))
        if speed > s.max_joint_speed:
            self._fail(f"joint speed limit: in force mode the arm moves at {speed:.2f} rad/s (limit "
                       f"{s.max_joint_speed:g})")
        p, _ = self.kin.tcp_pose(q)
        if np.any(p < np.asarray(s.workspace_lo)) or np.any(p > np.asarray(s.workspace_hi)):
            self._fail(f"workspace: in force mode the TCP reached {np.round(p, 3).tolist()} m, outside the box "
                       f"{list(s.workspace_lo)} .. {list(s.workspace_hi)}")

    def _wrench(self, R_ws: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Raw-sensor-convention wrench (sensor frame, torques about the sensor origin) at joints q."""
        if self.wrench_source == "ft_raw":
            return np.asarray(self.rtde_r.getFtRawWrench(), dtype=float)
        w = self.params.tcp_force_sign * np.asarray(self.rtde_r.getActualTCPForce(), dtype=float)
        # actual_TCP_force: base frame, torques about the TCP. Move the torques to the sensor origin
        # (tau_s = tau_tcp + (p_tcp - p_s) x f), rotate into the sensor frame, and add back the tool
        # weight the robot compensated.
        p_tcp, _ = self.kin.tcp_pose(q)
        p_s, _ = self.kin.sensor_pose(q)
        tau_s = w[3:] + np.cross(p_tcp - p_s, w[:3])
        return np.concatenate([R_ws.T @ w[:3], R_ws.T @ tau_s]) - self._comp.gravity_wrench(R_ws)

    def _check_command(self, q: np.ndarray, q_from: np.ndarray | None, dt: float | None) -> None:
        s = self.safety
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            self._fail(f"invalid joint command {q!r}")
        if dt is not None and q_from is not None:
            speed = float(np.max(np.abs(q - q_from))) / dt
            if speed > s.max_joint_speed:
                self._fail(f"joint speed limit: command needs {speed:.2f} rad/s (limit {s.max_joint_speed:g})")
        p, _ = self.kin.tcp_pose(q)
        lo, hi = np.asarray(s.workspace_lo), np.asarray(s.workspace_hi)
        if np.any(p < lo) or np.any(p > hi):
            self._fail(f"workspace: commanded TCP {np.round(p, 3).tolist()} m is outside the box "
                       f"{list(s.workspace_lo)} .. {list(s.workspace_hi)}")

    def _call(self, fn, *args: object):
        """A control-interface call; ur_rtde raises RuntimeError when the socket breaks."""
        try:
            return fn(*args)
        except RuntimeError as exc:
            self._fail(f"RTDE link to {self.params.host} lost ({exc})")

    def _servo(self, q: np.ndarray) -> None:
        p = self.params
        if not self._call(self.rtde_c.servoJ, q.tolist(), 0.0, 0.0, self.control_dt, p.servo_lookahead,
                          p.servo_gain):
            self._refused("servoJ")

    def _servo_path(self, q_a: np.ndarray, q_b: np.ndarray, duration: float) -> None:
        """Stream servoJ along a smooth (cosine) joint-space line from q_a to q_b over duration s."""
        n = max(int(round(duration / self.control_dt)), 1)
        for i in range(1, n + 1):
            t0 = self.rtde_c.initPeriod()
            a = 0.5 - 0.5 * np.cos(np.pi * i / n)
            self._check_link()
            self._servo(q_a + a * (q_b - q_a))
            self.rtde_c.waitPeriod(t0)

    def _stop_and_retract(self, q: np.ndarray, f: float) -> None:
        reason = f"force limit: |F| = {f:.1f} N over {self.safety.force_limit:g} N; stopped and retracted"
        self.status = f"stopped: {reason}"
        self._failed = self._failed or reason
        self.events.append(reason)
        if self._fm_on:  # leave force mode first (it would fight the retract on its compliant axes)
            self._leave_force_mode()
            with contextlib.suppress(Exception):
                q = self._q()  # retract from where the arm is now
        self._retract(q)
        self._stop_motion()
        raise BackendError(reason)

    def _retract(self, q: np.ndarray) -> None:
        """Back off `retract_distance` along -tool z from q over `retract_time` (if the link is up)."""
        if self.rtde_c is not None and self._link_up():
            try:
                _, R = self.kin.tcp_pose(q)
                dx = np.concatenate([-self.safety.retract_distance * R[:, 2], np.zeros(3)])
                J = self.kin.jacobian(q)
                q_up = q + np.linalg.lstsq(J, dx, rcond=None)[0]
                self._servo_path(q, q_up, self.safety.retract_time)
                self.events.append(f"retracted {self.safety.retract_distance * 1e3:.0f} mm along -tool z")
            except BackendError:
                pass

    def safety_stop(self, reason: str, retract: bool = False) -> None:
        """The control loop stopped the run by its own check (a non-finite or malformed command, the
        contact force over the scenario's limit, which its estimator can see a tick before this layer
        does): stop the arm as this layer's own checks do, retracting first when `retract`. Never raises."""
        if self._failed is not None:
            return  # this layer already stopped the arm
        self.status = f"stopped: {reason}"
        self._failed = reason
        self.events.append(f"loop stop: {reason}")
        with contextlib.suppress(Exception):  # noqa: BLE001 - best effort; close() still sends servoStop
            if retract:
                self._leave_force_mode()  # forceModeStop first: force mode would fight the retract
                self._retract(self._q())
            self._stop_motion()


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(x):g}" for x in v) + "]"


def params_from_scenario(scn, host: str, *, dry_run: bool = False, wrench_source: str = "auto",
                         echo: Callable[[str], None] | None = None, rt_priority: int | None = None) -> RTDEParams:
    """RTDEParams with the scenario's control rate, force limit and servoJ lookahead/gain (from
    `scn.robot`, the same profile the simulation's servo model uses; other limits: safe defaults,
    or `safety.workspace_lo/hi`, `safety.max_joint_speed`, `safety.watchdog_periods` if the scenario
    defines them)."""
    sc = scn.safety
    kw = {k: getattr(sc, k) for k in ("workspace_lo", "workspace_hi", "max_joint_speed", "watchdog_periods",
                                      "retract_distance") if hasattr(sc, k)}
    safety = RTDESafety(force_limit=sc.force_limit, **kw)
    # servoJ's smoothing from the scenario's robot profile (ideal: 0.1 s / 300, URScript's defaults)
    params = RTDEParams(host=host, control_rate=scn.timing.control_rate, wrench_source=wrench_source,
                        servo_lookahead=scn.robot.lookahead_time, servo_gain=scn.robot.gain,
                        dry_run=dry_run, safety=safety, echo=echo, rt_priority=rt_priority)
    return params


def from_scenario(scn, host: str, *, dry_run: bool = False, wrench_source: str = "auto",
                  kinematics: Kinematics | None = None, echo: Callable[[str], None] | None = None,
                  rt_priority: int | None = None) -> RTDEBackend:
    """An RTDEBackend (connected) with `params_from_scenario`'s parameters, and the scenario's arm and
    tool (kinematics and payload, as the control loop has them) unless `kinematics` is given."""
    from cfpc_mj.robot.estimator import tool_params_for
    from cfpc_mj.robot.kinematics import kinematics_for

    # kinematics_for decides when the scenario's arm or tool needs its own model (the default one otherwise)
    kinematics = kinematics or kinematics_for(scn)
    return RTDEBackend(params_from_scenario(scn, host, dry_run=dry_run, wrench_source=wrench_source, echo=echo,
                                            rt_priority=rt_priority),
                       kinematics=kinematics, tool=tool_params_for(scn.grinder.tool_mass, scn.grinder.tool_com))
