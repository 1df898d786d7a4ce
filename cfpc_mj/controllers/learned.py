"""A learned residual on CFPC (issue 22, item 3): a small MLP trained with PPO on the Gymnasium environment
(`cfpc_bench/Grinding-v0`, residual mode over `cfpc`) and run here in plain numpy, through the public
controller API, so it is ranked like every other controller. Training: benchmarks/train_residual_policy.py
(Stable-Baselines3, the optional `train` extra); the result and the verdict: docs/learned-controller.md.

What the controller computes each tick (exactly what the training environment does):

1. the base controller's Command (the built-in `cfpc` preset by default, built from
   cfpc_mj.controllers.force_position);
2. the environment's observation vector (cfpc_mj.gym.env.OBS_NAMES: 23 floats, NaN -> 0, clipped to the
   env's bounds), built from the Observation, the loop's contact state (the contact decision of the
   previous tick's Command, as the loop keeps it) and the run's duration;
3. a fixed normalisation z = clip((x - obs_offset) / obs_scale, -obs_clip, obs_clip) (stored in the
   weights file);
4. the actor's mean action u = W3 tanh(W2 tanh(W1 z + b1) + b2) + b3 (deterministic; the weights file's
   matrices, in float64), clipped to [-1, 1];
5. the height residual h = action_scale * u (m, along the nominal normal), and h = 0 while the contact
   state is False (the residual acts only in contact: the approach is the base controller's own, so that
   the policy can neither hurry nor delay the touch);
6. the Command moved by h along the nominal normal (as GrindingEnv's residual "normal" action: the base
   command's position + h * normal, its orientation, contact decision and values kept); h == 0 returns
   the base Command itself, so zero weights are the base controller bit for bit.

Frames and units: world, m, s, N (cfpc_mj.api). The weights file (.npz): W1 (23, H1), b1, W2 (H1, H2), b2,
W3 (H2, 1), b3, obs_offset, obs_scale (23), obs_clip, action_scale (the scale it was trained with); a
JSON sidecar of the same stem records what it was trained on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cfpc_mj.api import PHASES, Command, ContactDetector, ControlContext, Observation

#: The shipped policy's folder and file.
POLICY_DIR = Path(__file__).with_name("policies")
DEFAULT_WEIGHTS = "residual_ppo.npz"
#: The action scale (m per unit of the policy's output) the shipped policy was trained with.
TRAIN_ACTION_SCALE = 0.0002
#: The loop's contact detector hold (s; cfpc_mj.loop.runner.DETECTOR_HOLD_S), for a base controller that
#: leaves contact to the loop (Command.contact None).
_DETECTOR_HOLD_S = 0.01

# The environment's observation bounds (cfpc_mj.gym.env.OBS_LOW / OBS_HIGH; tests/test_learned.py checks
# they agree), so that this module needs neither gymnasium nor the simulator.
_F, _M = 1000.0, 100.0
OBS_HIGH = np.array([_F, _F, _F, _F, _F, _F, _M, _M, _M, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 10.0,
                     1.0, 1.0, 1.0, 1.0, 1.0])
OBS_LOW = np.concatenate([-OBS_HIGH[:18], np.zeros(5)])
_LO, _HI = OBS_LOW.tolist(), OBS_HIGH.tolist()

#: The fixed observation normalisation the policy is trained with (x - offset) / scale, clipped to +-OBS_CLIP:
#: forces 10 N, the force error 1 N, torques 1 N m, position errors 1 mm, velocities 10 mm/s, heights 10 mm,
#: s 0.1 m, the rest 1.
OBS_OFFSET = np.zeros(23)
OBS_SCALE = np.array([10.0, 10.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3, 0.01, 0.01, 0.01,
                      0.01, 0.01, 0.1, 1.0, 1.0, 1.0, 1.0, 1.0])
OBS_CLIP = 5.0
_CONTACT = 19  # index of the contact state in the observation vector


def obs_vector(obs: Observation, contact: bool, duration: float) -> np.ndarray:
    """The environment's observation vector (cfpc_mj.gym.env.OBS_NAMES order; its compiled _obs_vector,
    operation for operation) from an Observation, the loop's contact state and the run's duration (s:
    n_ticks x dt)."""
    x = [0.0] * 23
    f_n, f_d = obs.f_n, obs.f_d
    x[0], x[1], x[2] = f_n, f_d, f_n - f_d
    x[3:9] = np.asarray(obs.wrench, dtype=float).tolist()
    p = np.asarray(obs.tcp_pos, dtype=float).tolist()
    r = np.asarray(obs.ref_pos, dtype=float).tolist()
    v = np.asarray(obs.tcp_vel, dtype=float).tolist()
    base, normal = obs.surface_point, obs.normal
    h_tcp = 0.0
    for i in range(3):
        x[9 + i] = p[i] - r[i]
        x[12 + i] = v[i]
        h_tcp += (p[i] - base[i]) * normal[i]
    x[15], x[16], x[17], x[18], x[19] = obs.h_ref, h_tcp, obs.s, obs.t / duration, float(contact)
    x[20 + PHASES.index(obs.phase)] = 1.0
    for i in range(23):
        val = x[i]
        x[i] = 0.0 if val != val else min(max(val, _LO[i]), _HI[i])
    return np.array(x)


class ResidualPolicy:
    """The actor of the trained policy in numpy: weights and the observation normalisation from an .npz.

    `action(x)` is the deterministic action in [-1, 1] for an observation vector x (23, the env's);
    `residual(x, scale)` the height residual (m): scale * action, 0 while x's contact state is 0."""

    def __init__(self, weights: dict[str, np.ndarray]) -> None:
        self.layers = []
        i = 1
        while f"W{i}" in weights:
            self.layers.append((np.asarray(weights[f"W{i}"], dtype=np.float64),
                                np.asarray(weights[f"b{i}"], dtype=np.float64)))
            i += 1
        if len(self.layers) < 1:
            raise ValueError("a policy needs at least one layer (W1, b1)")
        self.obs_offset = np.asarray(weights.get("obs_offset", OBS_OFFSET), dtype=np.float64)
        self.obs_scale = np.asarray(weights.get("obs_scale", OBS_SCALE), dtype=np.float64)
        self.obs_clip = float(weights.get("obs_clip", OBS_CLIP))
        self.action_scale = float(weights.get("action_scale", TRAIN_ACTION_SCALE))
        n_in = self.layers[0][0].shape[0]
        if n_in != 23 or self.obs_scale.shape != (23,) or self.layers[-1][0].shape[1] != 1:
            raise ValueError(f"the policy must map 23 observations to 1 action, got {n_in} -> "
                             f"{self.layers[-1][0].shape[1]}")

    @classmethod
    def load(cls, path: str | Path) -> ResidualPolicy:
        """A policy from an .npz (see the module doc)."""
        with np.load(path) as data:
            return cls({k: data[k] for k in data.files})

    def normalise(self, x: np.ndarray) -> np.ndarray:
        """The policy's input: (x - obs_offset) / obs_scale, clipped to +-obs_clip."""
        return np.clip((x - self.obs_offset) / self.obs_scale, -self.obs_clip, self.obs_clip)

    def mean(self, x: np.ndarray) -> np.ndarray:
        """The actor's mean action (1,), unclipped: tanh hidden layers, a linear output."""
        z = self.normalise(x)
        *hidden, (w_out, b_out) = self.layers
        for w, b in hidden:
            z = np.tanh(z @ w + b)
        return z @ w_out + b_out

    def action(self, x: np.ndarray) -> float:
        """The deterministic action in [-1, 1] (what Stable-Baselines3's predict gives, clipped to the box)."""
        u = float(self.mean(x)[0])
        return min(max(u, -1.0), 1.0)

    def residual(self, x: np.ndarray, scale: float) -> float:
        """The height residual (m): scale * action, 0 while the observation's contact state is 0."""
        return residual_height(self.action(x), x, scale)


def residual_height(u: float, x: np.ndarray, scale: float) -> float:
    """The height residual (m) of an action u (clipped to [-1, 1]) at observation vector x: scale * u in
    contact, 0 before (the training environment's wrapper and the controller share this function)."""
    if x[_CONTACT] < 0.5:
        return 0.0
    return scale * min(max(float(u), -1.0), 1.0)


def apply_residual(cmd: Command, obs: Observation, h: float) -> Command:
    """cmd moved by h (m) along the nominal normal, as GrindingEnv's residual "normal" action: h == 0 gives
    cmd itself; else its position + h * normal, orientation, contact and values kept."""
    if h == 0.0 or type(cmd) is not Command:
        return cmd
    (nx, ny, nz) = obs.normal
    px, py, pz = np.asarray(cmd.pos, dtype=float).tolist()
    return cmd._replace(pos=np.array([px + h * nx, py + h * ny, pz + h * nz]))


def weights_path(name: str) -> Path:
    """A weights file: a bare file name is looked up in cfpc_mj/controllers/policies/, anything else is a path."""
    p = Path(name)
    return POLICY_DIR / p if p.name == name else p


@dataclass(frozen=True)
class LearnedResidualParams:
    """The learned residual on a built-in controller.

    weights: the policy's .npz (a bare name: in cfpc_mj/controllers/policies/; default the shipped PPO policy).
    action_scale (m): height residual per unit of the policy's output, at most this far along the normal
    (the shipped policy was trained with 0.2 mm). base: the built-in force/position preset the residual
    is added to ('cfpc', 'hfpc', 'cfpc-robust', 'hfpc-naive'; trained on 'cfpc')."""

    weights: str = DEFAULT_WEIGHTS
    action_scale: float = TRAIN_ACTION_SCALE
    base: str = "cfpc"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.action_scale) and self.action_scale >= 0):
            raise ValueError(f"action_scale is {self.action_scale}: must be a finite number of metres >= 0")


class LearnedResidual:
    """A PPO-trained height residual on the base preset (see the module doc). Channels: the base
    controller's, plus `residual_h` (m, the residual added along the normal this tick) and `policy_u` (1,
    the policy's clipped action)."""

    Params = LearnedResidualParams

    def __init__(self, params: LearnedResidualParams = LearnedResidualParams()) -> None:
        from cfpc_mj.controllers import force_position as fp

        if not isinstance(params, LearnedResidualParams):
            raise TypeError(f"params must be LearnedResidualParams, got {type(params).__name__}")
        self.params = params
        self.base = fp.ForcePositionController(fp.preset(params.base))
        path = weights_path(params.weights)
        if not path.is_file():
            raise FileNotFoundError(f"policy weights not found: {path}")
        self.policy = ResidualPolicy.load(path)
        self.contact = False

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {**self.base.channels(), "residual_h": (), "policy_u": ()}

    def reset(self, ctx: ControlContext) -> None:
        self.base.reset(ctx)
        self.contact = False  # the loop's contact state before the first tick
        self.detector = ContactDetector(ctx.contact_threshold, int(round(_DETECTOR_HOLD_S / ctx.dt)))
        n_ticks = int(round(ctx.scenario.timing.duration / ctx.dt))
        self.duration = n_ticks * ctx.dt

    def step(self, obs: Observation) -> Command:
        cmd = self.base.step(obs)
        x = obs_vector(obs, self.contact, self.duration)
        u = self.policy.action(x)
        h = residual_height(u, x, self.params.action_scale)
        # the loop's contact state for the next tick: the Command's decision, or the loop's own detector
        c = cmd.contact if type(cmd) is Command else None
        self.contact = c if c is not None else self.detector(obs.f_n)
        out = apply_residual(cmd, obs, h)
        if type(out) is Command:
            out = out._replace(values={**(out.values or {}), "residual_h": h, "policy_u": u})
        return out


def describe(p: LearnedResidualParams) -> str:
    return (f"learned residual (a PPO-trained MLP run in numpy, weights {p.weights}) on {p.base}: up to "
            f"{p.action_scale * 1e3:g} mm along the normal, in contact only")


def tuning_record(weights: str = DEFAULT_WEIGHTS) -> dict:
    """The tuning record of a weights file: the JSON sidecar of the same stem that the training script writes
    (its "tuning" holds the scenarios, profile, duration, training and eval seeds)."""
    import json

    return json.loads(weights_path(weights).with_suffix(".json").read_text())


#: name -> (class, default params, the description from the params), for the preset table
#: (controllers/presets.py), like field.py's FIELD_PRESETS.
LEARNED_PRESETS: dict[str, tuple[type, object, object]] = {
    "learned-residual": (LearnedResidual, LearnedResidualParams(), describe),
}

__all__ = ["DEFAULT_WEIGHTS", "LEARNED_PRESETS", "OBS_CLIP", "OBS_HIGH", "OBS_LOW", "OBS_OFFSET", "OBS_SCALE",
           "POLICY_DIR", "TRAIN_ACTION_SCALE", "LearnedResidual", "LearnedResidualParams", "ResidualPolicy",
           "apply_residual", "describe", "obs_vector", "residual_height", "tuning_record", "weights_path"]
