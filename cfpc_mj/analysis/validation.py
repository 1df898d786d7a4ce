"""A recorded real force trace beside the simulation of the scenario and controller that model it.

A recording is an `.npz` with arrays `t` (s) and `force` (N, the true normal force, compressive > 0),
optionally `f_desired_line` ((n, 2): t, N) or `f_desired` (scalar or like t); or a CSV with a header
naming columns `t` and `force` (and optionally `f_desired`). Time 0 is first contact: where the force
first exceeds CONTACT_FRACTION (20 %) of its largest value (at least 5 N: a digitised or real trace
reads a few N of noise before contact); a recording whose contact so found is more than 50 ms away
from t = 0 is shifted so that it is at 0. The simulated trace (its true contact force) is aligned the
same way, so both are summarised by the same signatures (cfpc_mj.analysis.signatures) over the same
windows.

A recording can also be the folder of a `cfpc-bench run` (trace.npz + meta.json: a run on the robot, or against
`cfpc-bench emulate`). Its force is the true contact force when the trace has one (a simulated run), else the
measured (filtered) force, the only one a robot has; the simulated side is then read on its measured force too,
signatures and metrics alike (`force_source`), so that the two are compared like for like. Beside the
signatures, the run's own metrics (cfpc_mj.analysis.metrics: overshoot, settling, RMSE, peak) of both runs and
their relative differences (`compare_metrics`).
"""

from __future__ import annotations

import csv
import math
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cfpc_mj.analysis.metrics import Metrics, compute_metrics
from cfpc_mj.analysis.signatures import signatures
from cfpc_mj.errors import CfpcError
from cfpc_mj.loop.trace import Trace, TraceError

#: Tolerances of the validation (issue 21): the simulated impact peak within 40 % of the real one, the
#: dominant frequency within 30 %.
PEAK_TOL, FREQ_TOL = 0.40, 0.30
#: A recording's contact more than this far from t = 0 (s) is realigned (see the module doc).
ALIGN_TOL_S = 0.05
#: Contact: the first sample over this share of the trace's largest force, and over CONTACT_MIN_N.
CONTACT_FRACTION, CONTACT_MIN_N = 0.2, 5.0
SIGNATURE_UNITS = {"f_d": "N", "peak_N": "N", "lost_frac": "1", "f_dom_Hz": "Hz", "hold_mean_N": "N",
                   "hold_std_N": "N", "settle_s": "s"}


#: The run metrics a run-folder validation puts side by side (cfpc_mj.analysis.metrics), with their units.
METRIC_KEYS = {"overshoot_pct": "% of f_d", "settling_time": "s", "rmse": "N", "peak_force_n": "N"}


class RecordingError(CfpcError, ValueError):
    """A recording cannot be read; the message names the file and what is wrong (exit 2)."""


@dataclass
class Recording:
    """A force trace: t (s, contact at 0), force (N), f_desired (N: scalar, like t, or (n, 2) line)."""

    t: np.ndarray
    force: np.ndarray
    f_desired: object
    source: str
    #: a run folder's: its trace (as recorded) and which force `force` is ('true' | 'measured')
    trace: Trace | None = None
    force_source: str = "true"


def is_run_dir(path: str | Path) -> bool:
    """Whether `path` is the folder of a `cfpc-bench run` (it holds trace.npz)."""
    return Path(path).is_dir() and (Path(path) / "trace.npz").is_file()


def load_run(path: str | Path) -> Recording:
    """A run folder (trace.npz + meta.json) as a recording: its true contact force if the trace has one,
    else its measured force (see the module doc). RecordingError if it is not a readable run."""
    path = Path(path)
    if not is_run_dir(path):
        raise RecordingError(f"{path}: not a run folder (no trace.npz)")
    if not (path / "meta.json").is_file():
        raise RecordingError(f"{path}: a run folder needs its meta.json beside trace.npz")
    try:
        trace = Trace.load(path)
    except TraceError as exc:
        raise RecordingError(str(exc)) from None
    if not isinstance(trace.meta.get("scenario"), dict):
        raise RecordingError(f"{path}/meta.json: no scenario (not written by `cfpc-bench run`)")
    if trace.n < 16:
        raise RecordingError(f"{path}: the run has {trace.n} ticks (>= 16 needed)")
    source = "true" if np.any(np.isfinite(trace["f_true"])) else "measured"
    return run_recording(trace, source, str(path))


def run_recording(trace: Trace, source: str = "true", name: str = "simulation") -> Recording:
    """A run's trace as a recording on its `source` force ('true': f_true, 'measured': f_meas), t = 0 at
    first contact, the desired force per sample."""
    t = np.asarray(trace["t"], dtype=float)
    f = np.nan_to_num(np.asarray(trace["f_true" if source == "true" else "f_meas"], dtype=float))
    t0 = contact_time(t, f) or 0.0
    f_d = np.nan_to_num(np.asarray(trace["f_des"], dtype=float))
    return Recording(t - t0, f, f_d, name, trace, source)


def measured_only(trace: Trace) -> Trace:
    """A copy of the trace without its ground truth (f_true NaN), as a robot records it: its metrics are
    then computed on the measured force (cfpc_mj.analysis.metrics picks f_true when there is one)."""
    data = {k: np.array(trace[k]) for k in trace.data}
    data["f_true"] = np.full(trace.n, np.nan)
    return Trace(capacity=trace.n, data=data, n=trace.n, meta=dict(trace.meta))


def run_metrics(rec: Recording, status: str = "ok") -> Metrics:
    """The run metrics of a run-folder recording, on its force source."""
    if rec.trace is None:
        raise ValueError("run_metrics needs a recording read from a run (load_run / run_recording)")
    trace = rec.trace if rec.force_source == "true" else measured_only(rec.trace)
    return compute_metrics(trace, status)


def _rel(a: float | None, b: float | None) -> float | None:
    """(b - a) / |a|, None when either is undefined or a is 0."""
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or a == 0:
        return None
    return (b - a) / abs(a)


def compare_metrics(real: Metrics, sim: Metrics) -> dict:
    """METRIC_KEYS of both runs and the relative differences (sim - real) / |real| (None where undefined):
    {'force_source', 'units', 'real', 'sim', 'rel_diff', 'status': {real, sim}}."""
    def val(m: Metrics, k: str) -> float | None:
        v = getattr(m, k)
        return None if v is None or not math.isfinite(v) else float(v)

    r = {k: val(real, k) for k in METRIC_KEYS}
    s = {k: val(sim, k) for k in METRIC_KEYS}
    return {"force_source": real.force_source, "units": dict(METRIC_KEYS), "real": r, "sim": s,
            "rel_diff": {k: _rel(r[k], s[k]) for k in METRIC_KEYS},
            "status": {"real": real.status, "sim": sim.status}}


def load_recording(path: str | Path) -> Recording:
    """Read an .npz or .csv recording (see the module doc); RecordingError on anything else."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    if path.suffix.lower() == ".npz":
        t, force, f_d = _read_npz(path)
    elif path.suffix.lower() == ".csv":
        t, force, f_d = _read_csv(path)
    else:
        raise RecordingError(f"{path}: not a recording (.npz with t and force, or .csv with columns t,force)")
    if t.ndim != 1 or t.shape != force.shape or t.size < 16:
        raise RecordingError(f"{path}: t and force must be 1-D of the same length (>= 16 samples); got "
                             f"{t.shape} and {force.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(force))):
        raise RecordingError(f"{path}: t and force must be finite numbers")
    if np.any(np.diff(t) <= 0):
        raise RecordingError(f"{path}: t must increase strictly")
    t = align_contact(t, force)
    return Recording(t, force, f_d, str(path))


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray, object]:
    try:
        with np.load(path, allow_pickle=False) as z:
            if "t" not in z.files or "force" not in z.files:
                raise RecordingError(f"{path}: an .npz recording needs arrays 't' and 'force'; it has: "
                                     f"{', '.join(z.files) or 'none'}")
            t, force = np.asarray(z["t"], dtype=float), np.asarray(z["force"], dtype=float)
            f_d = z["f_desired_line"] if "f_desired_line" in z.files else (
                z["f_desired"] if "f_desired" in z.files else None)
            return t, force, None if f_d is None else np.asarray(f_d, dtype=float)
    except (OSError, ValueError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{path}: not a readable .npz ({' '.join(str(exc).split())[:120]})") from None


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, object]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RecordingError(f"{path}: not a readable CSV ({exc})") from None
    if not rows or not {"t", "force"} <= set(rows[0]):
        raise RecordingError(f"{path}: a CSV recording needs a header with columns t and force")
    try:
        t = np.array([float(r["t"]) for r in rows])
        force = np.array([float(r["force"]) for r in rows])
        f_d = np.array([float(r["f_desired"]) for r in rows]) if "f_desired" in rows[0] else None
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: a value is not a number ({exc})") from None
    return t, force, f_d


def contact_time(t: np.ndarray, force: np.ndarray) -> float | None:
    """Time (s) of first contact (see the module doc); None if the force never reaches CONTACT_MIN_N."""
    f = np.asarray(force, dtype=float)
    level = max(CONTACT_MIN_N, CONTACT_FRACTION * float(np.max(f))) if f.size else CONTACT_MIN_N
    over = np.nonzero(f > level)[0]
    return float(t[over[0]]) if len(over) else None


def align_contact(t: np.ndarray, force: np.ndarray) -> np.ndarray:
    """t shifted so that first contact is at 0, when it is more than ALIGN_TOL_S from 0."""
    t0 = contact_time(t, force)
    return t - t0 if t0 is not None and abs(t0) > ALIGN_TOL_S else t


def sim_recording(trace) -> Recording:
    """The simulated run as a recording: its true contact force (N), t = 0 at first contact, the largest
    desired force (the .npz / .csv validation; a run folder's uses run_recording)."""
    t = np.asarray(trace["t"], dtype=float)
    f = np.nan_to_num(np.asarray(trace["f_true"], dtype=float))
    t0 = contact_time(t, f) or 0.0
    f_d = np.asarray(trace["f_des"], dtype=float)
    return Recording(t - t0, f, float(np.nanmax(f_d)) if len(f_d) else math.nan, "simulation")


def compare_signatures(real: Recording, sim: Recording) -> dict:
    """Signatures of both and their verdicts: {'real', 'sim', 'checks': {name: {ratio, tol, ok}}}."""
    f_d = real.f_desired if real.f_desired is not None else sim.f_desired
    s_real = signatures(real.t, real.force, f_d)
    s_sim = signatures(sim.t, sim.force, sim.f_desired)
    checks = {}
    for name, tol in (("peak_N", PEAK_TOL), ("f_dom_Hz", FREQ_TOL)):
        a, b = s_real.get(name), s_sim.get(name)
        ratio = b / a if a and b is not None else None
        checks[name] = {"ratio": ratio, "tol": tol, "ok": ratio is not None and abs(ratio - 1.0) <= tol}
    return {"real": s_real, "sim": s_sim, "checks": checks}
