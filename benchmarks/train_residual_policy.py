"""Train the learned residual on CFPC (issue 22, item 3): PPO on `cfpc_bench/Grinding-v0`, tuning split only.

    pip install -e ".[train]"        # stable-baselines3 + torch: a separate venv, not the project's
    nice -n 10 python benchmarks/train_residual_policy.py [--steps 301056] [--eval-every 16384] [--seed 0]
    python benchmarks/train_residual_policy.py --replot      # redraw the PNG from the JSON

What is trained: a height residual (m, along the nominal normal) on the built-in `cfpc` preset, the env's
residual "normal" action, through the wrapper `ResidualTrainEnv` below, which shares its observation
normalisation and its action -> residual mapping with the numpy controller (cfpc_mj/controllers/learned.py):
policy input clip(x / obs_scale, -5, 5) of the env's 23-float observation x; output u in [-1, 1]; residual
h = TRAIN_ACTION_SCALE (0.2 mm) * u, and h = 0 (reward 0 too) until the loop's contact state is on: the
approach is cfpc's own, so that the policy can neither hurry nor delay the touch to game the reward.

Reward (`train_reward`), per tick in contact, e = f_n - f_d (N, the measured force after the step): -min(e^2, 1)
when e <= 0 and -OVER_WEIGHT (20) * min(e^2, 25) when e > 0, minus the env's contact-loss and over-force terms and
100 on a safety stop (the env's RewardConfig with force_scale 1 N, error_clip 1 N^2); 0 before contact. The
ranking puts overshoot first: an over-force error costs 20 times an under-force one, and an under-force error
of over 1 N (the rise after the touch) no more than 1 a tick, so that the policy gains little by pushing in
early. Three earlier attempts, logged in benchmarks/learned/: the env's symmetric reward (error_clip 25 N^2)
learnt to cut the rise by pushing in at the touch, at 25 % overshoot (attempt1_symmetric_reward.log); with
over-force errors weighted 20x but the rise still costing up to 25 a tick, the same at 24 % overshoot
(attempt2_*); this reward with a 0.5 mm action scale, learning rate 3e-4 and log_std_init -1 diverged to 580 %
overshoot within 100k steps (attempt3_over_weight20_under_clip1.log): hence 0.2 mm, 1e-4, -1.5 and target_kl.

Split: scenario `plane` only, profile constant, 6 s episodes (benchmarks/splits.yaml's tuning split); training
episodes use sensor-noise seeds 103, 104, ... (one per episode); the evaluations run the tuning split's seeds
100, 101, 102, which training never sees, deterministically (the policy's mean), through the numpy policy
exported at that step, so the curve is what the shipped controller does. Never seeds 0-4 or any test-split
scenario (slope, curved, stepped, complex, casting, blade, the -ur5e worlds).

Writes benchmarks/learned/training_curve.json + training_curve.png and the final policy
cfpc_mj/controllers/policies/residual_ppo.npz + residual_ppo.json (the tuning record: scenarios, seeds, steps,
versions, date).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import time
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import numpy as np

# torch._dynamo before anything of cfpc_mj: with MUJOCO_GL=egl, importing dm_control (cfpc_mj's scene model;
# it opens Mesa's EGL, built on LLVM) and then triton (which torch's optimizers import through torch._dynamo,
# with its own LLVM) segfaults inside `import triton`; the other order works (shared/reference/
# field-controllers.md, "Training a learned controller here"). This script never renders either.
import torch
import torch._dynamo  # noqa: F401  (see above: must be imported before cfpc_mj / dm_control)
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from cfpc_mj.controllers import learned
from cfpc_mj.gym.env import GrindingEnv, RewardConfig
from cfpc_mj.robot.kinematics import Kinematics

ROOT = Path(__file__).resolve().parent.parent
OUT_DIR = ROOT / "benchmarks" / "learned"
POLICY = learned.POLICY_DIR / learned.DEFAULT_WEIGHTS

SCENARIO, PROFILE, DURATION = "plane", "constant", 6.0
EVAL_SEEDS = (100, 101, 102)  # the tuning split's seeds (benchmarks/splits.yaml): held out of training
TRAIN_SEED0 = 103  # training episode k uses seed TRAIN_SEED0 + k
FORBIDDEN_SEEDS = range(0, 5)  # the test split's seeds
REWARD = RewardConfig(force_scale=1.0, error_clip=1.0)
OVER_WEIGHT, OVER_CLIP = 20.0, 25.0  # an over-force error costs OVER_WEIGHT * min(e^2, OVER_CLIP) (e in N)
SCALE = learned.TRAIN_ACTION_SCALE
HYPER = {"policy": "MlpPolicy", "net_arch": [32, 32], "activation": "tanh", "n_steps": 2048, "batch_size": 256,
         "n_epochs": 5, "learning_rate": 1e-4, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2,
         "ent_coef": 0.0, "log_std_init": -1.5, "target_kl": 0.02, "n_envs": 1, "device": "cpu", "torch_threads": 1}


def make_env(kin: Kinematics) -> GrindingEnv:
    return GrindingEnv(SCENARIO, profile=PROFILE, controller="cfpc", duration=DURATION, max_height=SCALE,
                       reward=REWARD, kinematics=kin)


class ResidualTrainEnv(gym.Env):
    """The env as PPO sees it: normalised float32 observations, an action in [-1, 1] mapped to the height
    residual by learned.residual_height (0 before contact), the reward 0 before contact, one new training
    seed per episode."""

    def __init__(self, kin: Kinematics, seed0: int = TRAIN_SEED0) -> None:
        self.env = make_env(kin)
        self.observation_space = gym.spaces.Box(-learned.OBS_CLIP, learned.OBS_CLIP, (23,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.next_seed = seed0
        self.seeds: list[int] = []
        self.x = np.zeros(23)

    def _norm(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x - learned.OBS_OFFSET) / learned.OBS_SCALE, -learned.OBS_CLIP,
                       learned.OBS_CLIP).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        s = self.next_seed
        assert s not in FORBIDDEN_SEEDS and s not in EVAL_SEEDS
        self.next_seed += 1
        self.seeds.append(s)
        self.x, info = self.env.reset(seed=s)
        return self._norm(self.x), info

    def step(self, action):
        x0 = self.x
        h = learned.residual_height(float(np.asarray(action).reshape(-1)[0]), x0, SCALE)
        self.x, r, term, trunc, info = self.env.step(np.array([h]))
        return self._norm(self.x), train_reward(r, x0, self.x), term, trunc, info

    def close(self) -> None:
        self.env.close()


def train_reward(r_env: float, x0: np.ndarray, x1: np.ndarray) -> float:
    """The training reward of a step from observation x0 to x1 with the env's reward r_env: 0 before contact
    (x0's contact state 0), else r_env with its force term -min(e^2, error_clip) replaced by
    -OVER_WEIGHT * min(e^2, OVER_CLIP) for an over-force error e (x1's f_n - f_d, N) > 0."""
    if x0[19] < 0.5:
        return 0.0
    e = float(x1[2])
    if e > 0.0:
        r_env += min(e * e, REWARD.error_clip) - OVER_WEIGHT * min(e * e, OVER_CLIP)
    return float(r_env)


def export(model: PPO) -> dict[str, np.ndarray]:
    """The actor's weights (float32, x @ W + b layout) and the normalisation, as learned.ResidualPolicy reads them."""
    linears = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(model.policy.action_net)
    out: dict[str, np.ndarray] = {}
    for i, lin in enumerate(linears, 1):
        out[f"W{i}"] = lin.weight.detach().cpu().numpy().T.astype(np.float32)
        out[f"b{i}"] = lin.bias.detach().cpu().numpy().astype(np.float32)
    out.update(obs_offset=learned.OBS_OFFSET, obs_scale=learned.OBS_SCALE, obs_clip=np.float64(learned.OBS_CLIP),
               action_scale=np.float64(SCALE))
    return out


def evaluate(env: GrindingEnv, policy: learned.ResidualPolicy | None) -> dict:
    """Deterministic episodes on EVAL_SEEDS (None: cfpc alone): the training return (reward 0 before contact),
    true-force overshoot %, RMSE, status, per seed and their means."""
    runs = []
    for s in EVAL_SEEDS:
        x, _ = env.reset(seed=s)
        ret = 0.0
        while True:
            h = 0.0 if policy is None else policy.residual(x, SCALE)
            x1, r, term, trunc, info = env.step(np.array([h]))
            ret += train_reward(r, x, x1)
            x = x1
            if term or trunc:
                break
        m = info["metrics"]
        runs.append({"seed": s, "status": info["status"], "return": ret, "overshoot_pct": m["overshoot_pct"],
                     "rmse": m["rmse"], "rmse_traverse": m["rmse_traverse"], "peak_force_n": m["peak_force_n"],
                     "settling_time": m["settling_time"]})

    def mean(k: str) -> float:
        v = [r[k] for r in runs if r[k] is not None and math.isfinite(r[k])]
        return float(np.mean(v)) if v else float("nan")

    return {"return": mean("return"), "overshoot_pct": mean("overshoot_pct"), "rmse": mean("rmse"),
            "rmse_traverse": mean("rmse_traverse"), "settling_time": mean("settling_time"),
            "statuses": [r["status"] for r in runs], "runs": runs}


class EvalEvery(BaseCallback):
    def __init__(self, every: int, env: GrindingEnv, curve: list) -> None:
        super().__init__()
        self.every, self.env, self.curve = every, env, curve
        self.next_at = every
        self.t0 = time.perf_counter()

    def record(self) -> None:
        pol = learned.ResidualPolicy(export(self.model))
        ev = evaluate(self.env, pol)
        ev.update(steps=int(self.num_timesteps), wall_s=round(time.perf_counter() - self.t0, 1))
        self.curve.append(ev)
        print(f"  {ev['steps']:>7} steps {ev['wall_s']:>6.1f} s: return {ev['return']:9.2f}  overshoot "
              f"{ev['overshoot_pct']:6.2f} %  rmse {ev['rmse']:.3f} N  settling {ev['settling_time']:.3f} s  "
              f"{','.join(ev['statuses'])}", flush=True)

    def _on_rollout_start(self) -> None:
        # SB3: collect_rollouts (on_rollout_start, on_step ...) then train(): here the policy is the one
        # updated on every rollout so far
        if self.num_timesteps >= self.next_at:
            self.record()
            self.next_at += self.every

    def _on_step(self) -> bool:
        return True


def plot(curve: list, base: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [c["steps"] / 1e3 for c in curve]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for ax, key, title in zip(axes, ("return", "overshoot_pct", "rmse", "settling_time"),
                              ("eval return (training reward)", "true-force overshoot (%)",
                               "true-force RMSE after settling (N)", "settling time (s)"), strict=True):
        ax.plot(steps, [c[key] for c in curve], "o-", label="learned residual")
        ax.axhline(base[key], color="k", ls="--", lw=1, label="cfpc alone")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("environment steps (thousands)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"PPO residual on cfpc: {SCENARIO}, {DURATION:g} s, mean of eval seeds "
                 f"{', '.join(map(str, EVAL_SEEDS))}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=301_056, help="environment steps (rounded up to n_steps)")
    ap.add_argument("--eval-every", type=int, default=16_384, help="environment steps between evaluations")
    ap.add_argument("--seed", type=int, default=0, help="PPO's seed (torch, numpy, the action noise)")
    ap.add_argument("--out", type=Path, default=OUT_DIR)
    ap.add_argument("--policy", type=Path, default=POLICY)
    ap.add_argument("--replot", action="store_true", help="only redraw training_curve.png from training_curve.json")
    args = ap.parse_args()
    if args.replot:
        doc = json.loads((args.out / "training_curve.json").read_text())
        plot(doc["curve"], doc["cfpc"], args.out / "training_curve.png")
        return 0
    torch.set_num_threads(HYPER["torch_threads"])
    kin = Kinematics()
    train_env = ResidualTrainEnv(kin)
    eval_env = make_env(kin)
    t0 = time.perf_counter()
    base = evaluate(eval_env, None)
    print(f"cfpc alone: return {base['return']:.2f}, overshoot {base['overshoot_pct']:.2f} %, rmse "
          f"{base['rmse']:.3f} N ({time.perf_counter() - t0:.1f} s)", flush=True)
    model = PPO(HYPER["policy"], train_env, n_steps=HYPER["n_steps"], batch_size=HYPER["batch_size"],
                n_epochs=HYPER["n_epochs"], learning_rate=HYPER["learning_rate"], gamma=HYPER["gamma"],
                gae_lambda=HYPER["gae_lambda"], clip_range=HYPER["clip_range"], ent_coef=HYPER["ent_coef"],
                target_kl=HYPER["target_kl"],
                policy_kwargs={"net_arch": {"pi": HYPER["net_arch"], "vf": HYPER["net_arch"]},
                               "activation_fn": torch.nn.Tanh, "log_std_init": HYPER["log_std_init"]},
                seed=args.seed, device=HYPER["device"], verbose=0)
    curve: list = []
    cb = EvalEvery(args.eval_every, eval_env, curve)
    cb.init_callback(model)
    cb.record()  # step 0: the initial policy
    t_train = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=cb)
    cb.record()  # the final policy, after the last update
    wall = time.perf_counter() - t_train
    steps = int(model.num_timesteps)
    print(f"trained {steps} steps in {wall:.0f} s ({steps / wall:.0f} steps/s with the evaluations)", flush=True)

    weights = export(model)
    args.policy.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.policy, **weights)
    import gymnasium
    import stable_baselines3

    seeds = train_env.seeds
    tuning = {"scenarios": [SCENARIO], "profile": PROFILE, "duration": DURATION, "seeds": seeds,
              "eval_seeds": list(EVAL_SEEDS)}
    record = {
        "policy": args.policy.name, "controller": "learned-residual", "base": "cfpc", "algorithm": "PPO",
        "tuning": tuning, "steps": steps, "episodes": len(seeds), "train_seed": args.seed,
        "wall_time_s": round(wall, 1), "hyperparameters": HYPER,
        "action": {"kind": "height residual along the nominal normal, in contact only", "scale_m": SCALE},
        "observation": {"normalisation": "clip((x - obs_offset) / obs_scale, -obs_clip, obs_clip)",
                        "obs_clip": learned.OBS_CLIP},
        "reward": {**asdict(REWARD), "over_force_weight": OVER_WEIGHT, "over_force_clip": OVER_CLIP,
                   "before_contact": 0.0},
        "final_eval": {k: curve[-1][k] for k in ("return", "overshoot_pct", "rmse", "rmse_traverse", "settling_time",
                                                "statuses")},
        "cfpc_eval": {k: base[k] for k in ("return", "overshoot_pct", "rmse", "rmse_traverse", "settling_time",
                                           "statuses")},
        "versions": {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
                     "gymnasium": gymnasium.__version__, "numpy": np.__version__,
                     "python": platform.python_version()},
        "git_commit": git_commit(), "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "script": "benchmarks/train_residual_policy.py",
    }
    args.policy.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": SCENARIO, "profile": PROFILE, "duration": DURATION, "eval_seeds": list(EVAL_SEEDS),
           "train_seeds": [seeds[0], seeds[-1]] if seeds else [], "steps_total": steps, "wall_time_s": round(wall, 1),
           "metrics": "mean over the eval seeds: return (training reward, 0 before contact), true-force "
                      "overshoot_pct, rmse (N, from settling to the end), rmse_traverse (N), settling_time (s)",
           "cfpc": base, "curve": curve}
    (args.out / "training_curve.json").write_text(json.dumps(doc, indent=2) + "\n")
    plot(curve, base, args.out / "training_curve.png")
    print(f"wrote {args.policy} ({args.policy.stat().st_size} B), {args.policy.with_suffix('.json')}, "
          f"{args.out / 'training_curve.json'}, {args.out / 'training_curve.png'}")
    for e in (train_env, eval_env):
        e.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
