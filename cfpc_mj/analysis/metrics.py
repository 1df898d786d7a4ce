"""Per-run metrics from a trace (dataclass, JSON).

Overshoot is measured on the TRUE contact force (simulation ground truth), smoothed with a 20 ms
moving average, over the engagement window: from first true contact to the start of the traverse
(the desired force is held there). The same figure on the filtered F/T force is reported beside it.
When no ground truth exists (hardware), the measured force stands in and `force_source` says so.

Definitions (f: force along the tool axis, N; e = f - f_d):
- overshoot_n / overshoot_pct: max(e) in the engagement window, >= 0, in N and % of f_d there.
- settling_time: s from first contact until |e| stays within max(5% f_d, 0.5 N) to the window's end.
- steady_state_error: mean e over the last 0.3 s of the engagement window.
- rmse / max_abs_error: of e from settling to the end of the traverse.
- oscillation_pp: peak-to-peak e from settling to the end of the engagement window.
- contact_losses: times the true force drops below 0.2 N after first contact (hysteresis 1 N).
- tangential_rmse, tangential_max: RMS and largest TCP position error orthogonal to the tool axis (held
  along the nominal normal) during the traverse (m): tangential tracking, and how far a controller that
  slows its feed trails the path's reference.

Status: a run that completed ('ok' from the loop) is
- `degraded` when, after first contact, it lost contact (contact_losses > 0) or its force peaked
  over DEGRADED_PEAK_RATIO (1.5) x the largest desired force of the run;
- else `no-contact` when it never did the task: its force (true, else measured) never rose over the
  contact level CONTACT_ON_N (1 N), or the path's traverse never began (no contact detected, or
  detected too late for the dwell to end before the run's end: trace.meta 't_traverse_start' NaN,
  missing or after the last tick; a degraded run's reason says so too), or it began before the tool
  touched (a contact declared in free space: the dwell and the pass began in the air).
A benchmark must never call such a run ok (bench, the gate, the report and the robustness maps count
it failed; a no-contact run's metrics are not used). `status_reason` says why.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cfpc_mj.loop.trace import Trace
from cfpc_mj.outputs import atomic_write_text, dumps_strict

SMOOTH_S = 0.02
CONTACT_ON_N = 1.0
CONTACT_OFF_N = 0.2
#: A completed run whose force peaks over this multiple of the largest desired force is `degraded`.
DEGRADED_PEAK_RATIO = 1.5


@dataclass
class Metrics:
    status: str
    force_source: str
    f_desired_at_contact: float
    t_first_contact: float
    overshoot_n: float
    overshoot_pct: float
    overshoot_measured_n: float
    overshoot_measured_pct: float
    peak_force_n: float
    settling_time: float | None
    steady_state_error: float
    rmse: float
    max_abs_error: float
    oscillation_pp: float
    contact_losses: int
    tangential_rmse: float
    rmse_traverse: float
    max_abs_error_traverse: float
    status_reason: str = ""
    tangential_max: float = float("nan")

    def to_json(self) -> str:
        """Strict JSON: an undefined metric (NaN, e.g. never settled) is written as null."""
        return dumps_strict(asdict(self), indent=2)

    def save(self, out_dir: Path) -> Path:
        """Write metrics.json into out_dir (temporary file, then renamed into place); returns its path."""
        path = Path(out_dir) / "metrics.json"
        return atomic_write_text(path, self.to_json() + "\n")


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Causal moving average of x over n samples (no look-ahead; the first n-1 average what there is)."""
    if n <= 1 or len(x) < n:
        return x.copy()
    k = np.ones(n) / n
    y = np.convolve(x, k, mode="full")[: len(x)]  # causal moving average, no look-ahead
    y[: n - 1] = np.cumsum(x[: n - 1]) / np.arange(1, n)
    return y


def _overshoot(e: np.ndarray, sel: np.ndarray) -> float:
    return float(max(np.max(e[sel]), 0.0)) if np.any(sel) else float("nan")


def compute_metrics(trace: Trace, status: str = "ok") -> Metrics:
    """Metrics of a (possibly truncated) trace; NaN where a quantity is undefined. status: the loop's
    ('ok' | 'unstable' | 'failed'); an 'ok' run is downgraded to 'no-contact' or 'degraded' (see the
    module doc)."""
    m = _compute(trace, status)
    if m.status == "ok":
        missing = no_contact_reason(m, trace)
        reasons = degraded_reasons(m, trace)
        if reasons:  # touched, but badly: degraded (and why the traverse never began, if it did not)
            m.status, m.status_reason = "degraded", "; ".join(reasons + [missing] * bool(missing))
        elif missing:
            m.status, m.status_reason = "no-contact", missing
    elif not m.status_reason:
        m.status_reason = str(trace.meta.get("reason", ""))
    return m


def _meta_time(trace: Trace, key: str) -> float:
    """A phase time of trace.meta (s); NaN when missing or null (a loaded meta.json)."""
    try:
        return float(trace.meta.get(key))
    except (TypeError, ValueError):
        return float("nan")


def no_contact_reason(m: Metrics, trace: Trace) -> str:
    """Why a completed run never did the task ('' if it did): its force never rose over CONTACT_ON_N,
    or the traverse never began before the run's end (see the module doc)."""
    t = trace["t"]
    t_last = float(t[-1]) if len(t) else float("nan")
    src = "true contact force" if m.force_source == "true" else "measured force"
    if not np.isfinite(m.t_first_contact):
        peak = f"{m.peak_force_n:.2f} N" if np.isfinite(m.peak_force_n) else "n/a"
        return (f"no contact: the {src} peaked at {peak}, never over the contact level {CONTACT_ON_N:g} N "
                f"(run ended at t = {t_last:.3f} s)")
    t_det, t_trav = _meta_time(trace, "t_contact_detected"), _meta_time(trace, "t_traverse_start")
    if np.isfinite(t_trav) and t_trav <= t_last:
        if m.t_first_contact > t_trav:  # a contact declared in the air: the dwell and the pass began off the part
            return (f"touched too late: the traverse began at t = {t_trav:.3f} s, before the {src} first rose "
                    f"over {CONTACT_ON_N:g} N at t = {m.t_first_contact:.3f} s (contact was declared in free "
                    "space)")
        return ""
    if not np.isfinite(t_det):
        return (f"no contact detected: the {src} rose over {CONTACT_ON_N:g} N at t = {m.t_first_contact:.3f} s "
                f"but the loop never detected contact, so the traverse never began (run ended at t = "
                f"{t_last:.3f} s)")
    dwell = f", its dwell ends at t = {t_trav:.3f} s" if np.isfinite(t_trav) else ""
    return (f"contact too late: detected at t = {t_det:.3f} s{dwell}, after the run's end at t = "
            f"{t_last:.3f} s: the traverse never began")


def degraded_reasons(m: Metrics, trace: Trace) -> list[str]:
    """Why a completed run is not ok: contact lost after first contact, or a force peak over
    DEGRADED_PEAK_RATIO x the largest desired force (N, on the force metrics use)."""
    out = []
    if m.contact_losses > 0:
        out.append(f"lost contact {m.contact_losses} time(s) after first contact")
    f_d = trace["f_des"]
    f_d_max = float(np.nanmax(f_d)) if len(f_d) and np.any(np.isfinite(f_d)) else float("nan")
    if np.isfinite(m.peak_force_n) and f_d_max > 0 and m.peak_force_n > DEGRADED_PEAK_RATIO * f_d_max:
        out.append(f"force peaked at {m.peak_force_n:.1f} N, over {DEGRADED_PEAK_RATIO:g} x the desired "
                   f"{f_d_max:.1f} N")
    return out


def tool_axis(quat: np.ndarray) -> np.ndarray:
    """Unit outward direction of the tool axis (minus the TCP's z, world) from (n, 4) (w, x, y, z)."""
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    zx, zy, zz = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
    return -np.stack([zx, zy, zz], axis=1) / np.sqrt(zx * zx + zy * zy + zz * zz)[:, None]


def _compute(trace: Trace, status: str) -> Metrics:
    t = trace["t"]
    # the control period from the run's meta: over RTDE a stalled stream repeats the robot's timestamp,
    # so the median spacing of t can be 0
    dt = float(trace.meta.get("control_dt") or 0.0)
    if not dt > 0:
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        dt = dt if dt > 0 else 1.0
    n_s = max(1, int(round(SMOOTH_S / dt)))
    has_truth = np.any(np.isfinite(trace["f_true"]))
    f_raw = trace["f_true"] if has_truth else trace["f_meas"]
    f = smooth(np.nan_to_num(f_raw), n_s)
    f_meas = trace["f_meas"]
    f_d = trace["f_des"]
    e = f - f_d
    e_meas = f_meas - f_d

    on = np.nonzero(f > CONTACT_ON_N)[0]
    nan = float("nan")
    if len(on) == 0:
        return Metrics(status, "true" if has_truth else "measured", float(f_d[0]) if len(f_d) else nan,
                       nan, nan, nan, nan, nan, float(np.max(f)) if len(f) else nan, None, nan, nan, nan,
                       nan, 0, nan, nan, nan)
    i0 = int(on[0])
    t_trav = trace.meta.get("t_traverse_start", nan)
    t_end = trace.meta.get("t_traverse_end", nan)
    t_trav = t[-1] if not np.isfinite(t_trav) else t_trav
    t_end = t[-1] if not np.isfinite(t_end) else min(t_end, t[-1])
    engage = (t >= t[i0]) & (t < t_trav)
    f_d0 = float(f_d[i0])
    band = np.maximum(0.05 * np.abs(f_d), 0.5)
    outside = engage & (np.abs(e) > band)
    idx_eng = np.nonzero(engage)[0]
    if len(idx_eng) == 0:
        settle_i = None
    else:
        last_out = np.nonzero(outside)[0]
        settle_i = int(idx_eng[0]) if len(last_out) == 0 else int(last_out[-1]) + 1
        if settle_i > idx_eng[-1]:
            settle_i = None
    settling = None if settle_i is None else float(t[settle_i] - t[i0])
    after = (t >= (t[settle_i] if settle_i is not None else t_trav)) & (t <= t_end)
    eng_after = engage & after
    last = engage & (t >= t_trav - 0.3)
    trav = (t >= t_trav) & (t <= t_end)

    losses, in_contact = 0, True
    for x in f[i0:]:
        if in_contact and x < CONTACT_OFF_N:
            losses, in_contact = losses + 1, False
        elif not in_contact and x > CONTACT_ON_N:
            in_contact = True

    if np.any(trav):
        err = trace["tcp_pos"][trav] - trace["ref_pos"][trav]
        n_hat = tool_axis(trace["tcp_quat"][trav])  # the tool is held along the normal, any command
        tang = err - np.sum(err * n_hat, axis=1, keepdims=True) * n_hat
        tang_norm = np.sqrt(np.sum(tang**2, axis=1))
        tang_rmse = float(np.sqrt(np.mean(tang_norm**2)))
        tang_max = float(np.max(tang_norm))
    else:
        tang_rmse = tang_max = nan

    def rms(sel: np.ndarray) -> float:
        return float(np.sqrt(np.mean(e[sel] ** 2))) if np.any(sel) else nan

    def mx(sel: np.ndarray) -> float:
        return float(np.max(np.abs(e[sel]))) if np.any(sel) else nan

    os_n = _overshoot(e, engage)
    os_m = _overshoot(e_meas, engage)
    return Metrics(
        status=status,
        force_source="true" if has_truth else "measured",
        f_desired_at_contact=f_d0,
        t_first_contact=float(t[i0]),
        overshoot_n=os_n,
        overshoot_pct=100.0 * os_n / f_d0 if f_d0 > 0 else nan,
        overshoot_measured_n=os_m,
        overshoot_measured_pct=100.0 * os_m / f_d0 if f_d0 > 0 else nan,
        peak_force_n=float(np.max(f[i0:])),
        settling_time=settling,
        steady_state_error=float(np.mean(e[last])) if np.any(last) else nan,
        rmse=rms(after),
        max_abs_error=mx(after),
        oscillation_pp=float(np.ptp(e[eng_after])) if np.any(eng_after) else nan,
        contact_losses=losses,
        tangential_rmse=tang_rmse,
        tangential_max=tang_max,
        rmse_traverse=rms(trav),
        max_abs_error_traverse=mx(trav),
    )
