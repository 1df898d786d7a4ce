"""Contact detection you can trust (issue 11, item 4): false triggers in free space and the detection
delay, per sensor profile, as a trade-off over the detector's threshold and debounce.

    python benchmarks/bench_false_triggers.py [--hours 1] [--out benchmarks]

Method (per sensor profile; plane scenario at 500 Hz, ideal robot, the profile's own lag):
1. Free-space motion. One approach is simulated with the real loop (runner.run) and a noise-free
   sensor, the true surface 20 mm below the nominal one (offset -0.02 m; the reference bottoms out
   10 mm below nominal, so the tool never touches): the zeroing hold at the start pose (runner.zero_ticks), then
   `approach_s` s of the approach (2.5 s: the default scenario's time to its first contact). The
   noise-free F/T wrench and the joint angles of every tick are kept.
2. That motion is replayed `episodes` times (one simulated hour = 3600 s / `episode_s`, the hold plus
   the approach: 3 s with runner.ZERO_HOLD_S = 0.5 s and the default approach_s) through the
   profile's own sensor model, i.e. the SimBackend's sampling code (noise, resolution, bias, drift,
   low-pass, sample-and-hold, lag; one continuous random stream, seed 0), without stepping the
   physics again (the motion is the same every time; only the sensor differs). Each episode zeroes
   the estimator on its hold after the first runner.ZERO_SETTLE_S, as ControlLoop.start does, then runs the
   WrenchEstimator (gravity compensation + Kalman filter) over the approach: the free-space filtered
   force f_meas. A detector (force > threshold for `hold` ticks in a row, api.ContactDetector's rule)
   that latches in an episode is one false trigger (target: none). The margin: threshold minus the
   largest filtered excursion of the hour (N and in filtered-noise sigmas).
3. Detection delay: `contact_seeds` approaches into the real plane (offset -4 mm, k_e 2e4 N/m,
   10 mm/s) with the profile's sensor, the arm following the approach reference (position control:
   what the built-ins do before contact), stopped once the true force passes 20 N; the detector is
   applied to f_meas offline: delay = latch time - first tick with true contact force > 0.
Settings: threshold = factor x runner.contact_threshold(scn) (factors THRESHOLD_FACTORS; 1 = today's),
hold in ticks (HOLDS; runner.DETECTOR_HOLD_S / dt is today's). Both come from the code, not copies.

Writes benchmarks/false_triggers.json and benchmarks/false_triggers.png.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cfpc_mj.api import Command
from cfpc_mj.backends.sim import SimBackend
from cfpc_mj.loop import runner
from cfpc_mj.robot.estimator import WrenchEstimator
from cfpc_mj.robot.kinematics import Kinematics
from cfpc_mj.scene.scenario import SENSOR_PROFILE_NAMES, load_scenario

THRESHOLD_FACTORS = (0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0)
HOLDS = (1, 2, 5, 10, 20)
SENSORS = (None,) + SENSOR_PROFILE_NAMES  # None: the project's idealised sensor


class FollowReference:
    """Position control along the path's reference, never reporting contact (the approach as the
    built-ins fly it before contact)."""

    def reset(self, ctx) -> None:  # noqa: D102
        pass

    def step(self, obs) -> Command:  # noqa: D102
        return Command(obs.ref_pos, obs.ref_rot, False)


class _Recorder(SimBackend):
    """SimBackend that keeps the noise-free F/T wrench and the joint angles at every sensor sample."""

    def __init__(self, scn) -> None:
        super().__init__(scn)
        self.ideal: list[np.ndarray] = []
        self.q: list[np.ndarray] = []

    def _sample(self) -> None:
        self.ideal.append(self.data.sensordata[self._ft_sl].copy())
        self.q.append(self.data.qpos[self._q_sl].copy())
        super()._sample()


def scenario(sensor: str | None, offset: float = -0.004, seed: int = 0, duration: float = 4.0):
    """The plane scenario with a sensor profile (None: idealised), true-surface offset (m), seed."""
    scn = load_scenario("plane")
    d = scn.model_dump()
    d["sensor"] = {"profile": sensor} if sensor else {}
    d["surface"] = {**d["surface"], "offset": offset}
    d["timing"] = {**d["timing"], "duration": duration}
    d["seed"] = seed
    return type(scn).model_validate(d)


def record_free_space(approach_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(ideal wrench (k, 6), joint angles (k, 6)) of each sensor sample of one free-space approach
    (the reset's sample, the zeroing hold, then approach_s s of the approach)."""
    scn = scenario(None, offset=-0.02, duration=approach_s)
    d = scn.model_dump()
    d["sensor"] = {**d["sensor"], "noise_force": 0.0, "noise_torque": 0.0, "quant_force": 0.0,
                   "quant_torque": 0.0, "lag_ticks": 0}
    scn = type(scn).model_validate(d)
    backend = _Recorder(scn)
    res = runner.run(scn, FollowReference(), backend=backend)
    assert res.status == "ok" and np.nanmax(res.trace["f_true"]) == 0.0, "the free-space run touched"
    return np.array(backend.ideal), np.array(backend.q)


def free_space_maxima(sensor: str | None, ideal: np.ndarray, q: np.ndarray, episodes: int,
                      holds: tuple[int, ...]) -> tuple[np.ndarray, float, float]:
    """Per episode and hold: the largest h-tick running minimum of the free-space f_meas (N; the
    detector with hold h latches in that episode iff it exceeds the threshold). Also the filtered
    noise std (N) and today's threshold (N)."""
    scn = scenario(sensor)
    kalman = runner.kalman_for(scn)
    backend = SimBackend(scn)  # its sensor model only: sensordata is set, the physics never stepped
    kin = Kinematics()
    R = np.array([kin.tcp_pose_vel(qi, np.zeros(6))[1] for qi in q])
    backend.reset(q[0])
    est = WrenchEstimator(kalman, backend.control_dt)
    z, z_settle = runner.zero_ticks(backend.control_dt)
    n_app = len(ideal) - 1 - z
    out = np.empty((episodes, len(holds)))
    f = np.empty(n_app)
    sl = backend._ft_sl
    for e in range(episodes):
        zero = []
        for k in range(1, z + 1):  # the hold at the start pose: readings for the zeroing
            backend.data.sensordata[sl] = ideal[k]
            backend._sample()
            zero.append(backend.read().wrench)
        est.zero(np.array(zero[z_settle:]), R[z])
        for j, k in enumerate(range(z + 1, len(ideal))):
            backend.data.sensordata[sl] = ideal[k]
            backend._sample()
            _, filt = est.step(backend._lag[0], R[k])
            f[j] = -filt[2]
        for i, h in enumerate(holds):
            out[e, i] = np.max(np.lib.stride_tricks.sliding_window_view(f, h).min(axis=1)) if h > 1 else f.max()
    return out, runner.filtered_noise_std(scn, kalman), runner.contact_threshold(scn, kalman)


def contact_traces(sensor: str | None, seeds: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(t, f_meas, t_true_contact) of approaches into the plane, stopped once the true force > 20 N."""
    out = []
    for sd in range(seeds):
        scn = scenario(sensor, seed=sd)
        res = runner.run(scn, FollowReference(), stop_when=lambda tr, n: "20 N" if tr["f_true"][n - 1] > 20 else "",
                         stop_every=1)
        t, f, ft = res.trace["t"], res.trace["f_meas"], res.trace["f_true"]
        on = np.nonzero(ft > 0.0)[0]
        out.append((t, f, float(t[on[0]]) if len(on) else math.nan))
    return out


def latch_time(t: np.ndarray, f: np.ndarray, thr: float, hold: int) -> float:
    """Time (s) the detector (f > thr for `hold` ticks in a row) latches; NaN if never."""
    above = f > thr
    if hold > 1:
        above = np.lib.stride_tricks.sliding_window_view(above, hold).all(axis=1)
        idx = np.nonzero(above)[0]
        return float(t[idx[0] + hold - 1]) if len(idx) else math.nan
    idx = np.nonzero(above)[0]
    return float(t[idx[0]]) if len(idx) else math.nan


@dataclass
class Setting:
    """One detector setting's figures for one sensor: threshold (N), hold (ticks), false triggers in
    the free-space hour (episodes latched), delays (s) from true first contact (median, max over the
    contact approaches; NaN where it did not latch), early: contact approaches latched before contact."""

    factor: float
    threshold: float
    hold: int
    false_triggers: int
    delay_median: float
    delay_max: float
    early: int


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours of free space per sensor")
    ap.add_argument("--approach-s", type=float, default=2.5, help="s of approach per episode")
    ap.add_argument("--contact-seeds", type=int, default=10)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    a = ap.parse_args()
    t0 = time.perf_counter()
    ideal, q = record_free_space(a.approach_s)
    dt = 1.0 / load_scenario("plane").timing.control_rate
    ep_s = (len(ideal) - 1) * dt
    episodes = max(1, int(math.ceil(a.hours * 3600.0 / ep_s)))
    today_hold = int(round(runner.DETECTOR_HOLD_S / dt))
    holds = tuple(sorted(set(HOLDS) | {today_hold}))
    result = {"method": __doc__, "episode_s": ep_s, "episodes": episodes,
              "free_space_s": episodes * ep_s,
              "free_space_approach_s": (len(ideal) - 1 - runner.zero_ticks(dt)[0]) * dt,
              "today": {"threshold": "runner.contact_threshold(scn)", "hold_ticks": today_hold,
                        "hold_s": runner.DETECTOR_HOLD_S}, "sensors": {}}
    for sensor in SENSORS:
        ts = time.perf_counter()
        maxima, sigma, thr0 = free_space_maxima(sensor, ideal, q, episodes, holds)
        traces = contact_traces(sensor, a.contact_seeds)
        settings = []
        for fac in THRESHOLD_FACTORS:
            thr = fac * thr0
            for i, h in enumerate(holds):
                lat = [latch_time(t, f, thr, h) for t, f, _ in traces]
                early = sum(1 for lt, (_, _, tc) in zip(lat, traces, strict=True) if lt < tc)
                d = [lt - tc for lt, (_, _, tc) in zip(lat, traces, strict=True) if lt >= tc]
                settings.append(Setting(fac, thr, h, int(np.sum(maxima[:, i] > thr)),
                                        float(np.median(d)) if d else math.nan,
                                        float(np.max(d)) if len(d) == len(traces) else math.nan, early))
        peak = float(maxima[:, holds.index(1)].max())
        name = sensor or "idealised"
        result["sensors"][name] = {
            "filtered_noise_std_n": sigma, "threshold_today_n": thr0,
            "largest_free_space_f_meas_n": peak, "margin_n": thr0 - peak,
            "margin_sigmas": (thr0 - peak) / sigma if sigma > 0 else math.nan,
            "settings": [asdict(s) for s in settings], "wall_s": round(time.perf_counter() - ts, 1)}
        today = next(s for s in settings if s.factor == 1.0 and s.hold == today_hold)
        print(f"{name}: threshold {thr0:.2f} N (filtered sigma {sigma:.3f} N), largest free-space f_meas {peak:.2f} N "
              f"(margin {thr0 - peak:+.2f} N = {(thr0 - peak) / sigma:+.1f} sigma); today: "
              f"{today.false_triggers} false triggers in {episodes * ep_s / 3600:.2f} h, delay median "
              f"{1e3 * today.delay_median:.1f} ms, max {1e3 * today.delay_max:.1f} ms "
              f"({time.perf_counter() - ts:.0f} s)", flush=True)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "false_triggers.json").write_text(json.dumps(result, indent=1, allow_nan=True))
    plot(result, a.out / "false_triggers.png")
    print(f"wrote {a.out / 'false_triggers.json'} and false_triggers.png ({result['wall_s']} s)")


def plot(result: dict, path: Path) -> None:
    """Per sensor: false triggers per hour against the median detection delay, one line per hold
    (points: the threshold factors), today's setting circled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sens = result["sensors"]
    hours = result["free_space_s"] / 3600.0
    fig, axes = plt.subplots(1, len(sens), figsize=(4.2 * len(sens), 4.0), squeeze=False)
    for ax, (name, s) in zip(axes[0], sens.items(), strict=True):
        holds = sorted({x["hold"] for x in s["settings"]})
        for h in holds:
            pts = [x for x in s["settings"] if x["hold"] == h]
            ax.plot([1e3 * x["delay_median"] for x in pts], [x["false_triggers"] / hours + 0.1 for x in pts],
                    marker="o", ms=3, label=f"hold {h} ticks")
        today = next(x for x in s["settings"] if x["factor"] == 1.0 and x["hold"] == result["today"]["hold_ticks"])
        ax.plot([1e3 * today["delay_median"]], [today["false_triggers"] / hours + 0.1], "o", ms=12, mfc="none",
                mec="k", label="today")
        ax.set_yscale("log")
        ax.set_xlabel("median detection delay (ms)")
        ax.set_title(f"{name}: thr {s['threshold_today_n']:.2f} N, margin {s['margin_sigmas']:+.1f} σ", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("false triggers per hour (+0.1)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Contact detector: false triggers in {hours:.2f} h of free-space approach vs detection delay "
                 f"(thresholds {THRESHOLD_FACTORS[0]:g}-{THRESHOLD_FACTORS[-1]:g} x today's)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
