"""The RTDE backend's real client path (ur_rtde 1.6.5 over real sockets) against the emulator process.

The emulator always runs as a separate process (ur_rtde's constructors hold the GIL), on its own
127.x.y.z address so tests never collide on the fixed ports 30004/29999/30003, with a lifetime so a
stuck test cannot leak it. Fault times count from the emulator's first servoJ (RTDEBackend.reset
streams servoJ for about 0.5 s before the loop starts). It runs under SCHED_FIFO (`emulate --rt-priority`,
EMULATOR_RT_PRIORITY): a real control box is a computer of its own, and time-shared beside busy processes the
emulator's physics falls behind and catches up in bursts, its stream stalls, and the client reads that as delay
or a silent robot (cfpc_mj.rtde.realtime). Where SCHED_FIFO is refused it runs at normal priority.
No priority helps when the host of a virtual machine freezes it whole: a realtime test that fails across such
a freeze is reported skipped with the steal it caused (tests/vm_steal.py).
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")

#: real sockets against an emulator process, in real time (issue 13: run under load by .ci/run)
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

from cfpc_mj.backends.base import BackendError  # noqa: E402
from cfpc_mj.backends.rtde import RTDEBackend, RTDEParams  # noqa: E402
from cfpc_mj.robot.kinematics import Kinematics  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: SCHED_FIFO priority of every emulator the tests start (None: normal scheduling)
EMULATOR_RT_PRIORITY: int | None = 40
RECORDED = Path(__file__).parent / "data" / "ur_rtde_1_6_5_recipes.json"
_counter = itertools.count(1)


def fresh_host() -> str:
    """A loopback address no other test run (or a user's emulator on 127.0.0.1) is using."""
    pid = os.getpid()
    return f"127.{60 + pid % 150}.{pid // 150 % 250}.{next(_counter)}"


class EmulatorProcess:
    """`with EmulatorProcess(host, "--drop-after", "1") as emu:`; emu.lines is its stdout so far."""

    def __init__(self, host: str, *args: str, lifetime: float = 120.0, ready_timeout: float = 60.0,
                 rt_priority: int | None = EMULATOR_RT_PRIORITY) -> None:
        self.host = host
        rt = ["--rt-priority", str(rt_priority)] if rt_priority is not None else []
        self.args = ["--host", host, "--lifetime", str(lifetime), *rt, *args]
        self.ready_timeout = ready_timeout
        self.lines: list[str] = []
        self.proc: subprocess.Popen[str] | None = None
        self._ready = threading.Event()

    def __enter__(self) -> EmulatorProcess:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen([sys.executable, "-m", "cfpc_mj.emulator.server", *self.args], cwd=ROOT,
                                     env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        threading.Thread(target=self._pump, daemon=True).start()
        if not self._ready.wait(self.ready_timeout) or self.find("ERROR"):
            self.__exit__()
            raise RuntimeError(f"emulator did not start: {self.lines}")
        return self

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith(("READY", "ERROR")):
                self._ready.set()

    def __exit__(self, *exc: object) -> None:
        if self.proc is None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
        time.sleep(0.05)  # let the pump read the last lines

    def find(self, prefix: str) -> list[str]:
        return [ln for ln in list(self.lines) if ln.startswith(prefix)]


@pytest.fixture(scope="module")
def emu():
    with EmulatorProcess(fresh_host(), "--log-recipes") as e:
        yield e


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def hold_loop(be: RTDEBackend, seconds: float) -> int:
    """Command the current pose every tick for `seconds`; returns the ticks run."""
    q = be.read().q
    n = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        be.read()
        be.command(q)
        be.step()
        n += 1
    return n


# --- plain ur_rtde client against the emulator -------------------------------------------------------
def test_ur_rtde_recipes_match_recorded_list(emu):
    """ur_rtde's recipe layout is its own and changes between releases: pin 1.6.5 and check it."""
    r = rtde_receive.RTDEReceiveInterface(emu.host)
    c = rtde_control.RTDEControlInterface(emu.host)
    c.stopScript()
    c.disconnect()
    r.disconnect()
    got = []
    for ln in emu.find("RECIPE"):
        _, kind, rid, freq, names = ln.split(" ", 4)
        got.append({"kind": kind, "id": int(rid), "frequency": None if freq == "-" else float(freq),
                    "names": names.split(",")})
    want = json.loads(RECORDED.read_text())["by_controller_version"]["5.15.0.11"]
    assert got[:len(want)] == want
    assert len(want[0]["names"]) == 58 and len(want[1]["names"]) == 13 and len(want) == 2 + 23


def test_client_reads_servos_zeroes_and_stops(emu, kin):
    r = rtde_receive.RTDEReceiveInterface(emu.host)
    c = rtde_control.RTDEControlInterface(emu.host)
    try:
        assert r.isConnected() and c.isProgramRunning()
        q0 = np.array(r.getActualQ())
        p0, R0 = kin.tcp_pose(q0)
        assert p0[2] > 0.1 and R0[2, 2] < -0.99  # start pose above the plate, tool pointing down
        raw = np.array(r.getFtRawWrench())
        assert 10 < np.linalg.norm(raw[:3]) < 16  # the 1.35 kg tool hangs on the sensor (plus bias)
        assert c.zeroFtSensor()
        time.sleep(0.02)  # the receive session's next sample carries the new zero
        assert np.linalg.norm(np.array(r.getActualTCPForce())[:3]) < 2.0  # zeroed (sensor noise only)
        t1, w1 = r.getTimestamp(), time.monotonic()
        for i in range(250):  # 0.5 s of servoJ: joint 0 by +0.05 rad
            t = c.initPeriod()
            q = q0.copy()
            q[0] += 0.05 * (i + 1) / 250
            assert c.servoJ(q.tolist(), 0.0, 0.0, 0.002, 0.1, 300)
            c.waitPeriod(t)
        time.sleep(0.2)
        assert abs(r.getActualQ()[0] - q0[0] - 0.05) < 0.005
        # the robot clock runs in real time: against our clock over the same stretch (about 0.7 s, longer
        # on a loaded machine, where our own loop is late)
        assert r.getTimestamp() - t1 == pytest.approx(time.monotonic() - w1, abs=0.15)
        assert c.servoStop()
        c.stopScript()
        assert not c.isProgramRunning()
    finally:
        c.disconnect()
        r.disconnect()


# --- the backend against the emulator ----------------------------------------------------------------
def _quick(name: str, rate: float, duration: float, approach_speed: float = 0.02):
    """The scenario at `rate` (Hz) for `duration` (s); the default 20 mm/s approach touches after ~1.2 s
    instead of ~2.4 s, to keep tests short."""
    from cfpc_mj.scene.scenario import load_scenario

    scn = load_scenario(name)
    return type(scn).model_validate({
        **scn.model_dump(),
        "timing": {**scn.timing.model_dump(), "control_rate": rate, "duration": duration},
        "path": {**scn.path.model_dump(), "approach_speed": approach_speed},
    })


def test_backend_dry_run_streams_without_moving(emu):
    before = len(emu.find("SCRIPT"))
    be = RTDEBackend(RTDEParams(emu.host, dry_run=True))
    try:
        q0 = be.reset(np.array(be.rtde_r.getActualQ())).q
        t0 = time.monotonic()
        n = hold_loop(be, 0.3)
        assert time.monotonic() - t0 == pytest.approx(0.3, abs=0.1)
        r = be.read()
        # ~150 ticks at 500 Hz; a loaded machine runs fewer (late ticks are ours, not a failure)
        assert n > 20 and np.allclose(r.q, q0, atol=1e-3) and r.t > 0.2
        assert be.rtde_c is None
    finally:
        be.close()
    assert len(emu.find("SCRIPT")) == before  # no control script was ever uploaded


def test_backend_joint_speed_and_workspace_limits(emu):
    be = RTDEBackend(RTDEParams(emu.host))
    try:
        q = be.reset(np.array(be.rtde_r.getActualQ())).q
        jump = q.copy()
        jump[0] += 0.05  # 0.05 rad in one 2 ms tick = 25 rad/s
        with pytest.raises(BackendError, match="joint speed limit"):
            be.command(jump)
        assert be.events[-1] == "servoStop"
        with pytest.raises(BackendError, match="stopped earlier"):  # the stop latches
            be.command(q)
    finally:
        be.close()
    assert be.events[-1] == "stopScript"
    # the same checks guard a dry run (no control script: quicker to open and close)
    be = RTDEBackend(RTDEParams(emu.host, dry_run=True))
    try:
        # from where the arm is now: it settles 1-1.3 mrad after the stop (near the speed limit), and a dry
        # run checks the commands as a chain from the pose it is given
        q = be.reset(np.array(be.rtde_r.getActualQ())).q
        low = q.copy()
        low[1] += 0.001  # shoulder down a little (0.5 rad/s from the reading): within the speed limit
        z, z_low = be.kin.tcp_pose(q)[0][2], be.kin.tcp_pose(low)[0][2]
        assert z_low < z
        be.safety = replace(be.safety, workspace_lo=(-0.9, -0.9, z_low + 1e-4))  # the TCP now on its floor
        with pytest.raises(BackendError, match="workspace"):
            be.command(low)
    finally:
        be.close()


def test_backend_runs_the_controller_into_contact(emu):
    """The unchanged runner and CFPC controller on the emulated robot: touch the plate, hold 10 N."""
    from cfpc_mj.loop import runner

    scn = _quick("plane", 500.0, 3.0)
    be = RTDEBackend(RTDEParams(emu.host, control_rate=scn.timing.control_rate))
    res = runner.run(scn, runner.default_controller(scn, "cfpc"), backend=be)
    assert res.status == "ok", res.reason
    tr = res.trace
    assert tr.n == 1500
    assert np.all(np.isnan(tr["f_true"]))  # no ground truth over RTDE
    assert np.nanmax(tr["contact"]) == 1.0
    assert np.mean(tr["f_meas"][-250:]) == pytest.approx(10.0, abs=2.0)
    assert be.events[-2:] == ["servoStop", "stopScript"]


def test_cb3_at_125_hz_with_the_robots_tcp_force():
    """A CB3 controller (3.15): 125 Hz, no ft_raw_wrench, so the backend uses actual_TCP_force."""
    from cfpc_mj.loop import runner

    # the scenario's own 10 mm/s approach: at 125 Hz, over RTDE's extra latency (sample age up to one
    # period), the 20 mm/s approach went unstable in the traverse in 2 of 4 trials (simulation: stable)
    scn = _quick("plane", 125.0, 4.5, approach_speed=0.01)
    with EmulatorProcess(fresh_host(), "--version", "3.15.8.0", "--log-recipes") as emu:
        be = RTDEBackend(RTDEParams(emu.host, control_rate=125.0))
        assert be.version[:2] == (3, 15) and be.wrench_source == "tcp_force"
        res = runner.run(scn, runner.default_controller(scn, "cfpc"), backend=be)
        freqs = {ln.split()[3] for ln in emu.find("RECIPE O")}
    assert res.status == "ok", res.reason
    assert res.trace.n == 562 and freqs == {"125"}
    assert np.mean(res.trace["f_meas"][-60:]) == pytest.approx(10.0, abs=2.0)


# --- faults ------------------------------------------------------------------------------------------
class _TimedBackend(RTDEBackend):
    """Records when each tick read the robot and when the safety layer gave up (monotonic clock,
    which the emulator process shares)."""

    t_fail: float | None = None

    def read(self):
        self.t_reads = [*getattr(self, "t_reads", []), time.monotonic()]
        return super().read()

    def _fail(self, reason: str) -> None:
        if self.t_fail is None:
            self.t_fail = time.monotonic()
        super()._fail(reason)


def test_link_drop_stops_within_two_periods_and_keeps_trace():
    from cfpc_mj.loop import runner
    from cfpc_mj.scene.scenario import load_scenario

    scn = load_scenario("plane")
    scn = scn.model_copy(update={"timing": scn.timing.model_copy(update={"duration": 3.0})})
    with EmulatorProcess(fresh_host(), "--drop-after", "1.5") as emu:
        be = _TimedBackend(RTDEParams(emu.host))
        res = runner.run(scn, runner.default_controller(scn, "cfpc"), backend=be)
        drop = emu.find("DROP")
    assert res.status == "failed" and "lost" in res.reason, res.reason
    # the trace up to the drop is kept: every tick run before it, complete (how many depends on how long
    # the start-up took before the drop, 1.5 s after the first servoJ: fewer on a loaded machine)
    n = res.trace.n
    assert 0 < n < 1500
    assert np.all(np.isfinite(res.trace["t"][:n])) and np.all(np.isfinite(res.trace["q"][:n]))
    t_drop = float(drop[0].split()[1])
    assert be.t_fail is not None
    # "within two periods": at most two control ticks touch the dead link (the second one stops).
    # Wall time is reported, not asserted: a loaded 2-core CI box stretches single ticks to ~10 ms.
    ticks_after = sum(t > t_drop for t in be.t_reads)
    assert ticks_after <= 2, (ticks_after, f"{(be.t_fail - t_drop) * 1e3:.1f} ms")


def test_late_packets_fire_the_watchdog():
    with EmulatorProcess(fresh_host(), "--late-after", "0.7", "--late-gap", "0.3") as emu:
        be = RTDEBackend(RTDEParams(emu.host))
        try:
            be.reset(np.array(be.rtde_r.getActualQ()))
            with pytest.raises(BackendError, match="watchdog"):
                hold_loop(be, 3.0)
            assert be.events[-1] == "servoStop"
        finally:
            be.close()


def test_force_spike_stops_and_retracts(kin):
    with EmulatorProcess(fresh_host(), "--spike-after", "0.7", "--spike-force", "300") as emu:
        be = RTDEBackend(RTDEParams(emu.host))
        try:
            q0 = be.reset(np.array(be.rtde_r.getActualQ())).q
            with pytest.raises(BackendError, match="force limit"):
                hold_loop(be, 3.0)
            time.sleep(0.3)
            q1 = np.array(be.rtde_r.getActualQ())
        finally:
            be.close()
    dz = kin.tcp_pose(q1)[0] - kin.tcp_pose(q0)[0]
    assert dz[2] == pytest.approx(0.01, abs=0.003)  # backed off 10 mm along -tool z (= world up)
    assert np.linalg.norm(dz[:2]) < 0.002
    assert any("retracted" in e for e in be.events) and "servoStop" in be.events


def test_nothing_listening_fails_fast_with_a_clear_error():
    t = time.monotonic()
    with pytest.raises(BackendError, match="nothing is listening on 127"):
        RTDEBackend(RTDEParams(fresh_host()))
    assert time.monotonic() - t < 2.0


def test_silent_listener_fails_fast_with_a_clear_error():
    with EmulatorProcess(fresh_host(), "--silent") as emu:
        t = time.monotonic()
        with pytest.raises(BackendError, match="accepts connections but does not answer"):
            RTDEBackend(RTDEParams(emu.host, connect_timeout=1.5))
        assert time.monotonic() - t < 2.0


CTRL_C_CLIENT = """
import signal
import sys
# A process started from a background job inherits SIGINT ignored, and Python then installs no
# KeyboardInterrupt handler: restore it, as in a terminal where the user presses Ctrl-C.
signal.signal(signal.SIGINT, signal.default_int_handler)
from cfpc_mj.loop import runner
from cfpc_mj.backends.rtde import RTDEBackend, RTDEParams
from cfpc_mj.scene.scenario import load_scenario
scn = load_scenario("plane")
be = RTDEBackend(RTDEParams(sys.argv[1]))
print("CONNECTED", flush=True)
res = runner.run(scn, runner.default_controller(scn, "cfpc"), backend=be)
print("STATUS", res.status, res.reason, be.events, flush=True)
"""


def test_ctrl_c_stops_the_servo_and_the_script(tmp_path):
    script = tmp_path / "client.py"
    script.write_text(CTRL_C_CLIENT)
    with EmulatorProcess(fresh_host()) as emu:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        client = subprocess.Popen([sys.executable, str(script), emu.host], cwd=ROOT, env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            assert client.stdout is not None
            assert client.stdout.readline().startswith("CONNECTED")
            time.sleep(0.8)  # in the loop
            client.send_signal(signal.SIGINT)
            out, _ = client.communicate(timeout=15)
        finally:
            if client.poll() is None:
                client.kill()
                client.wait(timeout=5)
    assert "STATUS failed interrupted (Ctrl-C) ['servoStop', 'stopScript']" in out, out
    assert emu.find("LOG servoStop") and emu.find("LOG stopScript")


STALL_CLIENT = """
import sys
import time
import cfpc_mj.backends.rtde as rtde
import cfpc_mj.robot.estimator, cfpc_mj.robot.kinematics  # imported in the constructor otherwise
_start_guard = rtde._SetupWatchdog.__init__
def start_guard(self, *args):  # the deadline counts from here: the port probe before it has its own
    print("SETUP", time.monotonic(), flush=True)
    _start_guard(self, *args)
rtde._SetupWatchdog.__init__ = start_guard
rtde.RTDEBackend(rtde.RTDEParams(sys.argv[1], hard_deadline=float(sys.argv[2])))
print("CONSTRUCTED")
"""


def test_peer_that_stalls_inside_ur_rtde_setup_is_cut_off_by_the_hard_deadline(tmp_path):
    """Passes the port probe, then never answers a recipe: ur_rtde would block for ever with the GIL."""
    script = tmp_path / "client.py"
    script.write_text(STALL_CLIENT)
    with EmulatorProcess(fresh_host(), "--stall-setup") as emu:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        proc = subprocess.run([sys.executable, str(script), emu.host, "2.0"], cwd=ROOT, env=env, text=True,
                              capture_output=True, timeout=20)
        t_end = time.monotonic()  # before the emulator's own exit
    assert proc.returncode != 0 and "CONSTRUCTED" not in proc.stdout
    assert "did not finish within 2.0 s" in proc.stderr, proc.stderr
    t_setup = float(proc.stdout.split("SETUP", 1)[1].split()[0])
    # not before the 2 s deadline, and cut off by it: without the watchdog ur_rtde blocks until this test's
    # 20 s timeout. No tighter upper bound: the watchdog's wake-up, the kill and the reaping are at the
    # scheduler's mercy (5.5 s beside two busy processes and CI's own load, where an idle machine takes ~2.1 s)
    assert 2.0 <= t_end - t_setup < 12.0, (t_end - t_setup, proc.stderr)


def test_the_emulator_starts_a_ur10e_cell_at_its_own_start_pose():
    """The emulated arm of a UR10e scenario (jku-ramp) is the UR10e model, and its start pose is that arm's IK
    of the path's start (it was the UR5e's names and IK: the emulator could not start a UR10e cell)."""
    from cfpc_mj.backends.sim import nominal_surface
    from cfpc_mj.emulator.server import SimArm, default_q0
    from cfpc_mj.robot.kinematics import kinematics_for

    arm = SimArm("jku-ramp")
    assert arm.scenario.robot.arm == "ur10e"
    q0 = default_q0(arm)
    scn = arm.scenario
    nominal = nominal_surface(scn)
    want = nominal.point(scn.path.s_start) + scn.path.start_height * nominal.normal(scn.path.s_start)
    got, _ = kinematics_for(scn).tcp_pose(q0)
    assert np.allclose(got, want, atol=1e-4)
    arm.reset(q0)
    s = arm.state()
    assert np.allclose(s.tcp_pose[:3], want, atol=1e-3)  # MuJoCo's UR10e agrees: it stands where it should
