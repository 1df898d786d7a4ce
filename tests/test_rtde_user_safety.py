"""A user's controller on RTDE goes through the same safety layer: deliberately bad controllers, run with
`cfpc-bench run --backend rtde` against the emulator, are each stopped with a clear reason and the
trace so far kept. Runs at 125 Hz so the time-based watchdog (15 periods = 120 ms) leaves a loaded
machine plenty of slack; nothing here asserts on timing."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

rtde_receive = pytest.importorskip("rtde_receive")

#: real sockets against an emulator process, in real time (issue 13: run under load by .ci/run)
pytestmark = [pytest.mark.slow, pytest.mark.realtime]

from test_rtde_emulator import EmulatorProcess, _quick, fresh_host  # noqa: E402 (the sibling test module)

from cfpc_mj.cli.main import app  # noqa: E402
from cfpc_mj.resources import scenarios_dir  # noqa: E402
from cfpc_mj.robot.kinematics import Kinematics  # noqa: E402

cli = CliRunner()

BAD = '''
import numpy as np
from cfpc_mj import Command


class Base:
    def reset(self, ctx):
        pass

    def channels(self):
        return {"h": ()}


class Jump(Base):
    """Follows the reference, then from t = 0.3 s commands a TCP target 1 m above it."""

    def step(self, obs):
        cmd = Command.along_normal(obs, obs.h_ref, values={"h": obs.h_ref})
        return cmd if obs.t < 0.3 else cmd._replace(pos=cmd.pos + np.array([0.0, 0.0, 1.0]))


class NaN(Base):
    def step(self, obs):
        h = obs.h_ref if obs.t < 0.3 else float("nan")
        return Command.along_normal(obs, h, values={"h": h})


class Push(Base):
    """Ignores the force: lowers the tool at 20 mm/s to 15 mm below the nominal plate (about 200 N into
    the real one, 4 mm lower, at 20 kN/m)."""

    def step(self, obs):
        self.h = min(getattr(self, "h", obs.h_ref), obs.h_ref) - 0.02 * obs.dt
        self.h = max(self.h, -0.015)
        return Command.along_normal(obs, self.h, values={"h": self.h})
'''


@pytest.fixture(scope="module")
def emu():
    with EmulatorProcess(fresh_host(), lifetime=120.0) as e:
        yield e


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rtde_user")
    (d / "bad.py").write_text(BAD)
    raw = yaml.safe_load((scenarios_dir() / "plane.yaml").read_text())
    raw["path"].update(start_height=0.002)
    raw["timing"].update(control_rate=125.0, duration=3.0)
    (d / "quick125.yaml").write_text(yaml.safe_dump(raw))
    return d


def _run(emu, files, name: str, out):
    r = cli.invoke(app, ["run", str(files / "quick125.yaml"), "--backend", "rtde", "--host", emu.host,
                         "-c", f"{files / 'bad.py'}:{name}", "--out", str(out)])
    assert "Traceback" not in r.output, r.output
    assert r.exit_code == 3, r.output
    lines = [ln for ln in (getattr(r, "stderr", None) or r.output).splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("run stopped ("), lines
    meta = json.loads((out / "meta.json").read_text())
    with np.load(out / "trace.npz") as f:
        trace = {k: f[k] for k in ("t", "tcp_pos", "h")}
    assert 0 < len(trace["t"]) < 375 and np.isfinite(trace["h"]).all()  # the trace up to the stop is kept
    return lines[0], meta, trace


def _tcp_now(emu) -> np.ndarray:
    r = rtde_receive.RTDEReceiveInterface(emu.host)
    try:
        return Kinematics().tcp_pose(np.array(r.getActualQ()))[0]
    finally:
        r.disconnect()


def test_a_1_m_jump_is_stopped_by_the_joint_speed_limit(emu, files, tmp_path):
    line, meta, trace = _run(emu, files, "Jump", tmp_path)
    assert "run stopped (failed): joint speed limit" in line
    # not hidden by the IK step limit: 1 m from the reference, less the TCP's lag behind it (under 1 mm idle,
    # 1 mm seen after this machine was frozen by its host: tests/vm_steal.py)
    gap = re.search(r"\(the controller's TCP target was ([0-9.]+) m from the TCP\)", line)
    assert gap and float(gap.group(1)) == pytest.approx(1.0, abs=0.005), line
    assert meta["status"] == "failed" and meta["backend_events"][-2:] == ["servoStop", "stopScript"]
    assert trace["t"][-1] == pytest.approx(0.3, abs=0.02)  # stopped on the first bad tick
    assert np.ptp(trace["tcp_pos"][:, 2]) < 0.01  # the arm never went anywhere


def test_a_nan_command_is_stopped_by_the_loop(emu, files, tmp_path):
    line, meta, trace = _run(emu, files, "NaN", tmp_path)
    assert "run stopped (unstable): controller 'NaN' returned a non-finite or malformed command" in line
    events = meta["backend_events"]
    assert events[0].startswith("loop stop: controller 'NaN' returned a non-finite") and "servoStop" in events
    assert trace["t"][-1] < 0.31 and not any("retracted" in e for e in events)


def test_a_200_n_push_is_stopped_at_the_force_limit_and_retracted(emu, files, tmp_path):
    line, meta, trace = _run(emu, files, "Push", tmp_path)
    # whichever sees it first (the backend's check on its reading, or the loop's on its estimate), the
    # run stops at the 120 N limit and the arm backs off 10 mm
    assert ("force limit: |F| = " in line and "stopped and retracted" in line) or "over the safety limit 120 N" in line
    assert "retracted 10 mm along -tool z" in meta["backend_events"]
    assert trace["h"].min() > -0.015  # stopped long before the 200 N target depth
    dz = _tcp_now(emu)[2] - trace["tcp_pos"][-1, 2]
    assert dz > 0.006, dz  # backed off (10 mm commanded; the contact was pushing back)


def test_the_loops_force_stop_retracts_too(emu, files):
    """The loop's estimator can cross the limit a tick before the backend's own check (different
    zeroing): the arm must still be retracted, not just servoStopped where it presses."""
    from cfpc_mj.backends.rtde import RTDEBackend, RTDEParams, RTDESafety
    from cfpc_mj.controllers.registry import resolve
    from cfpc_mj.loop import runner

    scn = _quick("plane", 125.0, 3.0)
    scn = type(scn).model_validate({**scn.model_dump(), "path": {**scn.path.model_dump(), "start_height": 0.002},
                                    "safety": {"force_limit": 60.0}})
    be = RTDEBackend(RTDEParams(emu.host, control_rate=125.0, safety=RTDESafety(force_limit=200.0)))
    res = runner.run(scn, resolve(f"{files / 'bad.py'}:Push"), backend=be)
    assert res.status == "unstable" and "over the safety limit 60 N" in res.reason, res.reason
    assert be.events[0].startswith("loop stop: contact force") and "retracted 10 mm along -tool z" in be.events
    assert _tcp_now(emu)[2] - res.trace["tcp_pos"][res.trace.n - 1, 2] > 0.006
