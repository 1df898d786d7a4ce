"""Offline replay of a recorded run: re-filter the wrench and, on a trace of a controller with a weight
regulator (a weighted selection, CFPC), re-run that regulator.

For tuning `f_lim`, `lam` and the Kalman filter on real data (hardware traces) without moving a robot.
Input: a trace's `wrench_raw` (N, N m; sensor frame; already zeroed and gravity-compensated, the
contact wrench on the tool) and its `contact` flags. Output: a new trace with `wrench_filt`,
`innovation`, `wrench_world`, `f_meas` recomputed and, for a weighted-selection controller, the
force-axis selection weight `s_w[:, 2]` with the recorded (or given) f_lim and lam; every other channel
is copied. A trace of any other controller (HFPC, a user's) keeps the weights it recorded, if any:
replay works on what the trace recorded, never on a regulator its controller did not have.

What replay cannot do: it is open loop. The recorded motion came from the recorded controller, so the
new weights show what the regulator *would* have commanded on this force signal, not how the arm
would then have moved. Contact detection is not re-run (the recorded `contact` flags gate the
regulator, as in the controller), and the raw sensor signal before gravity compensation is not in the
trace, so tool mass and bias cannot be re-tuned here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cfpc_mj.controllers.regulator import weight_regulator
from cfpc_mj.loop.trace import Trace
from cfpc_mj.robot.estimator import KalmanParams, WrenchKalman


@dataclass(frozen=True)
class ReplayParams:
    """Overrides; None keeps what the trace's meta recorded. f_lim (N), lam (1); kalman: filter."""

    f_lim: float | None = None
    lam: float | None = None
    kalman: KalmanParams | None = None


def _recorded(trace: Trace) -> tuple[float, float, KalmanParams, float]:
    meta = trace.meta
    ctrl = meta.get("controller", {})
    kal = meta.get("kalman")
    kalman = KalmanParams(**kal) if isinstance(kal, dict) else KalmanParams()
    t = trace["t"]
    dt = float(meta.get("control_dt") or (np.median(np.diff(t)) if len(t) > 1 else 0.002))
    return float(ctrl.get("f_lim", 10.0)), float(ctrl.get("lam", 1.0)), kalman, dt


def has_regulator(trace: Trace) -> bool:
    """Whether the trace's controller had a weight regulator (selection 'weighted', f_lim and lam in its
    recorded parameters) whose weights it recorded (s_w)."""
    ctrl = trace.meta.get("controller", {})
    return (isinstance(ctrl, dict) and ctrl.get("selection") == "weighted" and "f_lim" in ctrl
            and "lam" in ctrl and "s_w" in trace.data)


def replay(trace: Trace, params: ReplayParams = ReplayParams()) -> Trace:
    """Re-filter and (weighted-selection traces only) re-regulate `trace` (see module docstring);
    returns a new Trace. Raises ValueError when f_lim or lam is given for a trace without a regulator."""
    f_lim0, lam0, kalman0, dt = _recorded(trace)
    regulate = has_regulator(trace)
    if not regulate and (params.f_lim is not None or params.lam is not None):
        ctrl = trace.meta.get("controller", {})
        name = ctrl.get("name", "?") if isinstance(ctrl, dict) else "?"
        raise ValueError(f"the trace was recorded with controller {name!r}, which has no weight regulator "
                         f"(selection {ctrl.get('selection', 'n/a') if isinstance(ctrl, dict) else 'n/a'}); "
                         "--f-lim and --lam apply to a weighted-selection (CFPC) trace only, the filter options "
                         "to any trace")
    f_lim = (params.f_lim if params.f_lim is not None else f_lim0) if regulate else None
    lam = (params.lam if params.lam is not None else lam0) if regulate else None
    kalman = params.kalman or kalman0
    n = trace.n
    out = Trace(capacity=n, data={k: v[:n].copy() for k, v in trace.data.items()}, n=n,
                meta={**trace.meta, "replay": {"f_lim": f_lim, "lam": lam, "kalman": kalman.__dict__,
                                               "weights": "recomputed" if regulate else "recorded",
                                               "source_f_lim": f_lim0 if regulate else None,
                                               "source_lam": lam0 if regulate else None}})
    kf = WrenchKalman(kalman, dt)
    kf.reset(np.zeros(6))
    raw = trace["wrench_raw"]
    contact = np.nan_to_num(trace["contact"]) > 0.5
    ctrl_meta = trace.meta.get("controller", {})
    latch = bool(ctrl_meta.get("latch_force_control", False)) if isinstance(ctrl_meta, dict) else False
    latched = False
    quat = trace["tcp_quat"]
    d = out.data
    for i in range(n):
        filt = kf.update(raw[i])
        d["wrench_filt"][i] = filt
        d["innovation"][i] = kf.innovation
        f = -float(filt[2])  # the surface pushes the tool along -z_tool: compressive > 0
        d["f_meas"][i] = f
        if regulate:
            if not contact[i]:
                latched, s_i = False, 1.0
            elif latched:
                s_i = 0.0
            else:
                s_i = float(weight_regulator(f, f_lim, lam))
                if latch and f >= f_lim:  # cfpc-robust: s stays 0 once the force reached f_lim
                    latched, s_i = True, 0.0
            d["s_w"][i, 2] = s_i
        if np.all(np.isfinite(quat[i])):
            R = _rot(quat[i])
            d["wrench_world"][i, :3] = R @ filt[:3]
            d["wrench_world"][i, 3:] = R @ filt[3:]
    return out


#: The unit of each number `compare` returns ("1": a ratio or a weight; "": a count).
COMPARE_UNITS = {"ticks": "", "contact_ticks": "", "f_ripple_before": "N", "f_ripple_after": "N",
                 "mean_abs_df": "N", "mean_abs_ds": "1", "force_control_fraction_before": "1",
                 "force_control_fraction_after": "1"}


def compare(before: Trace, after: Trace) -> dict[str, float]:
    """Summary numbers for the user: force ripple in contact (N, std of f_meas about its 50-tick
    moving mean: sensor noise left after the filter plus fast closed-loop oscillation), mean |change|
    of f_meas (N) and of the force-axis weight (1), and the fraction of contact ticks in pure force
    control (s_w = 0) before and after."""
    c = np.nan_to_num(before["contact"]) > 0.5

    def ripple(f: np.ndarray) -> float:
        if c.sum() < 60:
            return float("nan")
        fc = f[c]
        smooth = np.convolve(fc, np.ones(50) / 50, mode="same")
        return float(np.std((fc - smooth)[25:-25]))

    nan_col = np.full(before.n, np.nan)
    sw0 = before["s_w"][:, 2] if "s_w" in before.data else nan_col
    sw1 = after["s_w"][:, 2] if "s_w" in after.data else nan_col
    return {
        "ticks": float(before.n),
        "contact_ticks": float(c.sum()),
        "f_ripple_before": ripple(before["f_meas"]),
        "f_ripple_after": ripple(after["f_meas"]),
        "mean_abs_df": float(np.nanmean(np.abs(after["f_meas"] - before["f_meas"]))),
        "mean_abs_ds": float(np.nanmean(np.abs(sw1 - sw0))),
        "force_control_fraction_before": float(np.mean(sw0[c] < 1e-9)) if c.any() and "s_w" in before.data
        else float("nan"),
        "force_control_fraction_after": float(np.mean(sw1[c] < 1e-9)) if c.any() and "s_w" in after.data
        else float("nan"),
    }


def replay_run(run_dir: Path, out_dir: Path | None = None, params: ReplayParams = ReplayParams()
               ) -> tuple[Trace, dict[str, float]]:
    """Load a run folder (or trace.npz), replay it, optionally save to out_dir; returns (trace, summary)."""
    src = Trace.load(run_dir)
    new = replay(src, params)
    if out_dir is not None:
        new.save(Path(out_dir))
    return new, compare(src, new)


def kalman_with(base: KalmanParams, bandwidth_hz: float | None = None, meas_std_force: float | None = None
                ) -> KalmanParams:
    """The recorded filter with some fields changed (for CLI options)."""
    kw = {k: v for k, v in (("bandwidth_hz", bandwidth_hz), ("meas_std_force", meas_std_force)) if v is not None}
    return replace(base, **kw)


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
