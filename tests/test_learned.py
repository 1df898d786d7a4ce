"""The learned residual controller (cfpc_mj/controllers/learned.py): the shipped numpy policy and its tuning
record, its forward pass against the stored weights by hand, the controller reproducing the training
environment exactly (observation vector, normalisation, residual), a `plane` run, and zero weights = cfpc
bit for bit. No torch: the project's own venv. About 15 s."""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import numpy as np
import pytest

from cfpc_mj.analysis.metrics import compute_metrics
from cfpc_mj.controllers import learned
from cfpc_mj.controllers.learned import (
    LEARNED_PRESETS,
    LearnedResidual,
    LearnedResidualParams,
    ResidualPolicy,
    weights_path,
)
from cfpc_mj.loop import runner
from cfpc_mj.loop.trace import CHANNELS
from cfpc_mj.robot.kinematics import Kinematics
from cfpc_mj.scene.scenario import load_scenario

SHIPPED = weights_path(learned.DEFAULT_WEIGHTS)


def plane(duration: float = 5.0, seed: int = 100):
    scn = load_scenario("plane")
    d = {**scn.model_dump(), "timing": {**scn.timing.model_dump(), "duration": duration}, "seed": seed}
    return type(scn).model_validate(d)


def same_metrics(a: dict, b: dict) -> bool:
    """Equal metrics dicts, NaN equal to NaN."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and isinstance(b[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a)


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


@pytest.fixture(scope="module")
def shipped():
    with np.load(SHIPPED) as data:
        return {k: data[k] for k in data.files}


def test_the_shipped_policy_loads_small_with_its_tuning_record(shipped):
    from cfpc_mj.experiments.splits import load_splits

    assert SHIPPED.stat().st_size < 16_000  # a few KB
    pol = ResidualPolicy.load(SHIPPED)
    assert [w.shape for w, _ in pol.layers] == [(23, 32), (32, 32), (32, 1)]
    assert pol.action_scale == learned.TRAIN_ACTION_SCALE
    np.testing.assert_array_equal(pol.obs_scale, learned.OBS_SCALE)
    rec = json.loads(SHIPPED.with_suffix(".json").read_text())
    assert learned.tuning_record() == rec
    split = load_splits()
    assert rec["tuning"]["scenarios"] == ["plane"] and not set(rec["tuning"]["scenarios"]) & split.test_names()
    seeds = set(rec["tuning"]["seeds"]) | set(rec["tuning"]["eval_seeds"])
    assert seeds and min(seeds) >= 100 and not seeds & set(split.test_seeds)
    assert rec["steps"] > 0 and rec["versions"]["stable_baselines3"] and rec["versions"]["torch"]


def test_the_forward_pass_is_the_stored_weights_by_hand(shipped):
    """action(x) = clip(W3 . tanh(W2 . tanh(W1 . z + b1) + b2) + b3, -1, 1), z = clip(x / scale, -5, 5)."""
    x = np.array([9.5, 10.0, -0.5, 0.3, -0.2, -9.5, 0.01, -0.02, 0.003, 1e-4, -2e-4, -3.9e-3, 0.02, 0.0, -1e-3,
                  -0.004, -0.0041, 0.01, 0.45, 1.0, 0.0, 0.0, 1.0])
    w1, b1, w2, b2, w3, b3 = (shipped[k].astype(float) for k in ("W1", "b1", "W2", "b2", "W3", "b3"))
    z = [min(max((x[i] - shipped["obs_offset"][i]) / shipped["obs_scale"][i], -5.0), 5.0) for i in range(23)]
    h1 = [math.tanh(sum(z[i] * w1[i, j] for i in range(23)) + b1[j]) for j in range(32)]
    h2 = [math.tanh(sum(h1[i] * w2[i, j] for i in range(32)) + b2[j]) for j in range(32)]
    u = sum(h2[i] * w3[i, 0] for i in range(32)) + b3[0]
    want = min(max(u, -1.0), 1.0)
    pol = ResidualPolicy.load(SHIPPED)
    assert pol.action(x) == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert pol.residual(x, 0.0005) == pytest.approx(0.0005 * want, rel=1e-12, abs=1e-18)
    x[19] = 0.0  # out of contact: no residual
    assert pol.residual(x, 0.0005) == 0.0


def test_obs_bounds_are_the_envs():
    from cfpc_mj.gym.env import OBS_HIGH, OBS_LOW, OBS_NAMES

    np.testing.assert_array_equal(learned.OBS_HIGH, OBS_HIGH)
    np.testing.assert_array_equal(learned.OBS_LOW, OBS_LOW)
    assert len(OBS_NAMES) == 23 and OBS_NAMES[19] == "contact"


def test_the_controller_is_the_training_env_exactly_and_runs_plane_ok(kin):
    """The env in residual mode over cfpc driven by the numpy policy (as in training and its evaluations) and
    the controller in a plain run: same observation vectors, same commands, same trace, bit for bit."""
    from cfpc_mj.gym.env import GrindingEnv

    scn = plane(5.0)
    pol = ResidualPolicy.load(SHIPPED)
    env = GrindingEnv(scn, controller="cfpc", max_height=learned.TRAIN_ACTION_SCALE, kinematics=kin)
    x, _ = env.reset()
    ctrl = LearnedResidual()
    n_diff = 0
    while True:
        mine = learned.obs_vector(env.observation, bool(env.loop.contact), env.loop.n_ticks * env.loop.dt)
        n_diff += not np.array_equal(mine, x)
        x, _, term, trunc, info = env.step(np.array([pol.residual(x, learned.TRAIN_ACTION_SCALE)]))
        if term or trunc:
            break
    assert n_diff == 0
    res = runner.run(scn, ctrl, kinematics=kin)
    m = compute_metrics(res.trace, res.status)
    print(f"learned-residual on plane 5 s: {m.status} ({m.status_reason}), overshoot {m.overshoot_pct:.2f} %, "
          f"rmse {m.rmse:.3f} N")
    assert res.status == "ok" and m.status == "ok", m.status_reason
    assert res.trace.n == env.loop.trace.n
    for name in CHANNELS:
        np.testing.assert_array_equal(res.trace[name], env.loop.trace[name], err_msg=name)
    np.testing.assert_array_equal(res.trace["residual_h"], env.loop.trace["gym_action"][:, 0])
    assert same_metrics(info["metrics"], asdict(m))


def test_zero_weights_are_cfpc_bit_for_bit(tmp_path, shipped, kin):
    zero = {k: (np.zeros_like(v) if k[0] in "Wb" else v) for k, v in shipped.items()}
    path = tmp_path / "zero.npz"
    np.savez(path, **zero)
    scn = plane(5.0, seed=101)
    got = runner.run(scn, LearnedResidual(LearnedResidualParams(weights=str(path))), kinematics=kin)
    want = runner.run(scn, "cfpc", kinematics=kin)
    assert got.status == want.status == "ok" and got.trace.n == want.trace.n
    for name in (*CHANNELS, "s_w", "s_bin", "q_b", "q_k", "h_pos", "h_force", "h_cmd"):
        np.testing.assert_array_equal(got.trace[name], want.trace[name], err_msg=name)
    assert np.all(got.trace["residual_h"] == 0.0)
    assert same_metrics(asdict(compute_metrics(got.trace, got.status)),
                        asdict(compute_metrics(want.trace, want.status)))


def test_preset_entry_and_params():
    cls, params, describe = LEARNED_PRESETS["learned-residual"]
    assert cls is LearnedResidual and params == LearnedResidualParams() and params.base == "cfpc"
    assert "cfpc" in describe(params) and "0.2 mm" in describe(params)
    assert weights_path("residual_ppo.npz") == SHIPPED and SHIPPED.parent.name == "policies"
    with pytest.raises(ValueError):
        LearnedResidualParams(action_scale=-1.0)
    with pytest.raises(FileNotFoundError):
        LearnedResidual(LearnedResidualParams(weights="/nonexistent/p.npz"))
