"""The Gymnasium environment cfpc_bench/Grinding-v0 (cfpc_mj.gym.env): API conformance, seeding,
equality with `run` when it drives a built-in controller, ends of episodes, vector envs, headless
rendering, saving, and the same env over RTDE against the emulator. Short scenarios (2-2.5 s)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from cfpc_mj.analysis.metrics import compute_metrics  # noqa: E402
from cfpc_mj.gym.env import ACTION_CHANNEL, OBS_NAMES, GrindingEnv, RewardConfig, rollout  # noqa: E402
from cfpc_mj.gym.registration import ENTRY_POINT, ENV_ID  # noqa: E402
from cfpc_mj.loop import runner  # noqa: E402
from cfpc_mj.loop.trace import CHANNELS, Trace  # noqa: E402
from cfpc_mj.robot.kinematics import Kinematics  # noqa: E402
from cfpc_mj.scene.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def quick(name: str = "plane", duration: float = 2.5, **safety):
    """The scenario for `duration` s with a 20 mm/s approach (contact after ~1.2 s)."""
    scn = load_scenario(name)
    d = {**scn.model_dump(), "timing": {**scn.timing.model_dump(), "duration": duration},
         "path": {**scn.path.model_dump(), "approach_speed": 0.02}}
    if safety:
        d["safety"] = {**scn.safety.model_dump(), **safety}
    return type(scn).model_validate(d)


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


@pytest.fixture(scope="module")
def scn():
    return quick()


def _same(a: float, b: float, tol: float = 1e-9) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(a, str):
        return a == b
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol * max(1.0, abs(a))


def test_registered_on_import_of_cfpc_mj_without_importing_gymnasium():
    code = ("import sys, cfpc_mj; assert 'gymnasium' not in sys.modules, 'cfpc_mj imported gymnasium'\n"
            "import gymnasium; s = gymnasium.spec('cfpc_bench/Grinding-v0')\n"
            "assert 'cfpc_mj.gym.env' not in sys.modules; print(s.entry_point)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ENTRY_POINT
    assert gymnasium.spec(ENV_ID).entry_point == ENTRY_POINT  # and here: cfpc_mj.gym.env registers on import


@pytest.mark.slow
def test_check_env_passes(scn, kin):
    env = gymnasium.make(ENV_ID, scenario=scn, render_mode="rgb_array", kinematics=kin)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # gymnasium's checker warns (logger.warn -> warnings.warn "WARN: ...") on anything questionable
    msgs = [str(w.message) for w in caught if "WARN" in str(w.message) or "gymnasium" in (w.filename or "")]
    assert not msgs, msgs
    env.close()


def test_spaces_are_documented_and_bounded(scn, kin):
    env = GrindingEnv(scn, kinematics=kin)
    assert env.observation_space.shape == (len(OBS_NAMES),) and env.observation_space.dtype == np.float64
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert env.action_space.shape == (1,) and env.action_space.high[0] == 0.005
    cart = GrindingEnv(scn, action="cartesian", max_height=0.002, max_angle=0.02, kinematics=kin)
    assert cart.action_space.shape == (6,)
    np.testing.assert_array_equal(cart.action_space.high, [0.002] * 3 + [0.02] * 3)
    obs, info = env.reset(seed=1)
    assert obs in env.observation_space and obs.dtype == np.float64
    o = env.observation
    assert obs[OBS_NAMES.index("f_d")] == o.f_d and obs[OBS_NAMES.index("h_ref")] == o.h_ref
    assert obs[OBS_NAMES.index("phase_approach")] == 1.0
    with pytest.raises(ValueError, match="action"):
        GrindingEnv(scn, action="joint", kinematics=kin)


def test_same_seed_same_episode_other_seed_not(scn, kin):
    env = GrindingEnv(scn, kinematics=kin)

    def episode(seed: int, n: int = 400) -> tuple[np.ndarray, list[float]]:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out, rewards = [obs], []
        for _ in range(n):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            out.append(obs)
            rewards.append(r)
            assert not (term or trunc)
        return np.array(out), rewards

    a, ra = episode(5)
    b, rb = episode(5)
    np.testing.assert_array_equal(a, b)
    assert ra == rb
    c, _ = episode(6)
    assert not np.array_equal(a, c)  # other sensor noise (and other actions)
    assert env.episode_seed == 6


@pytest.mark.parametrize("controller,profile", [("cfpc", "constant"),
                                                pytest.param("hfpc", "variable", marks=pytest.mark.slow)])
def test_builtin_controller_through_the_env_reproduces_run(controller, profile, scn, kin):
    """The env with controller= and zero actions is that controller: run's metrics and trace."""
    seeded = scn.model_copy(update={"seed": 3})
    res = runner.run(seeded, controller, profile, kinematics=kin)
    want = asdict(compute_metrics(res.trace, res.status))
    env = GrindingEnv(scn, profile=profile, seed=3, controller=controller, kinematics=kin)
    info = rollout(env)
    assert res.status == "ok" and info["steps"] == res.trace.n
    # the env's verdict is metrics.py's: 2.5 s end in the dwell (contact ~1.2 s + 1.5 s), so no-contact
    assert info["status"] == want["status"] == "no-contact" and "traverse never began" in info["reason"]
    for k, v in want.items():
        assert _same(v, info["metrics"][k]), (k, v, info["metrics"][k])
    got = env.loop.trace
    for name in CHANNELS:
        np.testing.assert_array_equal(got[name], res.trace[name], err_msg=name)
    for name in ("s_w", "h_cmd", "q_b"):  # the controller's own channels are recorded too
        np.testing.assert_array_equal(got[name], res.trace[name], err_msg=name)
    assert np.all(got[ACTION_CHANNEL] == 0.0)
    assert got.meta["t_contact_detected"] == res.trace.meta["t_contact_detected"]


def test_truncated_at_the_scenario_end_with_metrics(kin):
    env = GrindingEnv(quick(duration=2.0), kinematics=kin)
    obs, _ = env.reset(seed=0)
    n = 0
    while True:
        obs, r, term, trunc, info = env.step(np.array([0.002]))  # 2 mm above the reference
        n += 1
        if term or trunc:
            break
    assert trunc and not term and n == 1000
    # following the reference 2 mm up still drives 4 mm into the plate (the reference aims 10 mm
    # below nominal, the plate is 4 mm low): it completes, but a benchmark calls that degraded
    assert info["status"] == "degraded" and info["metrics"]["t_first_contact"] > 0
    assert "peaked" in info["reason"] and info["metrics"]["peak_force_n"] > 15.0
    assert info["episode_seed"] == 0 and obs in env.observation_space
    assert env.metrics.status == "degraded"
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))


def test_terminated_on_the_safety_stop(kin):
    """Following the reference (which runs approach_depth into the nominal surface until contact is
    detected) on the 20 kN/m plate reaches about 90 N: over a 30 N safety limit."""
    env = GrindingEnv(quick(duration=2.5, force_limit=30.0), reward=RewardConfig(w_stop=50.0), kinematics=kin)
    env.reset(seed=0)
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(1))
        if term or trunc:
            break
    assert term and not trunc
    assert info["status"] == "unstable" and "safety limit" in info["reason"]
    assert r < -50.0
    assert info["metrics"]["status"] == "unstable" and info["metrics"]["peak_force_n"] > 25.0
    assert obs in env.observation_space


def test_reward_terms(kin):
    env = GrindingEnv(quick(), reward=RewardConfig(w_force=2.0, w_contact_loss=0.0, w_over=0.0), kinematics=kin)
    env.reset(seed=0)
    _, r, *_ = env.step(np.zeros(1))
    o = env.observation  # in free space: f_n ~ 0, f_d 10 N = f_desired_max -> about -2 * 1
    assert r == pytest.approx(-2.0 * min(((o.f_n - o.f_d) / 10.0) ** 2, 4.0))
    assert r == pytest.approx(-2.0, abs=0.1)


def test_cartesian_zero_equals_normal_zero_and_rotation_moves_the_tool(scn, kin):
    normal = GrindingEnv(scn, kinematics=kin)
    cart = GrindingEnv(scn, action="cartesian", kinematics=kin)
    on, _ = normal.reset(seed=2)
    oc, _ = cart.reset(seed=2)
    for _ in range(100):
        on, *_ = normal.step(np.zeros(1))
        oc, *_ = cart.step(np.zeros(6))
    np.testing.assert_array_equal(on, oc)
    for _ in range(300):
        cart.step(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05]))
    o = cart.observation
    R_rel = o.ref_rot.T @ o.tcp_rot
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R_rel) - 1) / 2)))
    assert angle == pytest.approx(0.05, abs=0.01)  # 0.05 rad about the world z, tracked by IK and servo


@pytest.mark.slow
def test_async_vector_env_with_two_envs(scn):
    envs = gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make(ENV_ID, scenario=scn, controller="cfpc")] * 2)
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, len(OBS_NAMES))
        for _ in range(50):
            obs, r, term, trunc, _ = envs.step(np.zeros((2, 1)))
        assert obs.shape == (2, len(OBS_NAMES)) and r.shape == (2,) and not term.any() and not trunc.any()
        assert not np.array_equal(obs[0], obs[1])  # two seeds: two noise streams
    finally:
        envs.close()


def test_rgb_array_renders_headless(scn, kin):
    env = GrindingEnv(scn, render_mode="rgb_array", render_size=(120, 160), kinematics=kin)
    env.reset(seed=0)
    a = env.render()
    for _ in range(200):
        env.step(np.zeros(1))
    b = env.render()
    assert a.shape == (120, 160, 3) and a.dtype == np.uint8
    assert a.std() > 5  # not a blank frame
    assert not np.array_equal(a, b)  # the arm moved
    assert GrindingEnv(scn, kinematics=kin).render() is None  # no render_mode: nothing
    env.close()


def test_save_episode_writes_trace_metrics_and_rrd(tmp_path, kin):
    from cfpc_mj.viz import rrd_read

    env = GrindingEnv(quick(duration=2.0), controller="cfpc", kinematics=kin)
    info = rollout(env, seed=4)
    paths = env.save_episode(tmp_path / "ep")
    for key in ("trace", "metrics", "meta", "rrd"):
        assert paths[key].is_file() and paths[key].stat().st_size > 0, key
    tr = Trace.load(tmp_path / "ep")
    assert tr.n == info["steps"] == 1000 and tr.meta["gym"]["episode_seed"] == 4
    assert json.loads(paths["metrics"].read_text())["overshoot_pct"] == pytest.approx(
        info["metrics"]["overshoot_pct"])
    assert rrd_read.entity_rows(paths["rrd"])["force/f_meas"] == 1000


@pytest.mark.slow
@pytest.mark.realtime
def test_the_env_over_rtde_against_the_emulator(kin):
    """The same env on the emulated UR (real ur_rtde client over loopback sockets), real time."""
    pytest.importorskip("rtde_control")
    from test_rtde_emulator import EmulatorProcess, fresh_host

    with EmulatorProcess(fresh_host()) as emu:
        env = GrindingEnv(quick(duration=3.5), backend=emu.host, controller="cfpc", kinematics=kin)  # to the traverse
        try:
            info = rollout(env)
        finally:
            env.close()
    assert info["status"] == "ok", info["reason"]
    assert info["steps"] == 1750
    assert info["metrics"]["force_source"] == "measured"  # no ground truth over RTDE
    assert math.isnan(info["f_true"])
    tr = env.loop.trace
    assert np.nanmax(tr["contact"]) == 1.0 and tr.meta["backend"] == "RTDEBackend"
    assert tr.meta["backend_events"][-2:] == ["servoStop", "stopScript"]
