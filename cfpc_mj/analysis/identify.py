"""The fits of `cfpc-bench identify` (pure numpy / scipy): recordings in, figures with a confidence out.

Units: s, rad, N, N m, Hz, m. Conventions:
- a *recording* is sampled per control tick: `t` (robot time of the reading, s), `q` (actual joints,
  rad), `cmd` (the joint command sent after that reading, rad), `wrench` (raw F/T, sensor frame).
  Over RTDE a reading can repeat (no new robot sample since the last tick): `unique_samples` drops the
  repeats. A command is stamped with the time of the reading it followed (plus, for a repeated
  reading, the time our loop took since that reading first arrived): the delay measured from there is
  the delay a controller sees, and the one a simulated world must reproduce (SimBackend applies a
  command from the time of the reading it followed).
- delay: time from a step's command crossing half of the step to the joint crossing half of it;
  bandwidth: -3 dB frequency of actual against commanded joint position (gain at 0.7-1.5 Hz as 1).
- servo model (scenario `robot: servo: ur-servoj`): actual = smooth_tau(delay_T(q_ideal)), with
  q_ideal the simulated ideal arm's response to the same commands (the model is linear and in series,
  so the order of the blocks does not matter): `fit_servo_model` finds T and tau.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize, signal

#: Reference band of the gain (Hz) for the -3 dB bandwidth.
REF_BAND = (0.7, 1.5)


@dataclass(frozen=True)
class Figure:
    """One identified figure: value, unit, a 1-sigma (or half-range) uncertainty and a confidence word
    (high | medium | low) with the reason."""

    value: float
    unit: str
    sigma: float = float("nan")
    confidence: str = "medium"
    note: str = ""

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def confidence(rel: float) -> str:
    """The confidence word of a figure with relative uncertainty rel: high (< 5 %), medium (< 15 %), low."""
    return "high" if rel < 0.05 else "medium" if rel < 0.15 else "low"


# --------------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------------
def unique_samples(t: np.ndarray) -> np.ndarray:
    """Indices of the readings that carry a new robot sample (the first of each run of equal t)."""
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = np.diff(t) > 0
    return np.flatnonzero(keep)


def command_stamps(t: np.ndarray, mono: np.ndarray | None) -> np.ndarray:
    """Robot-time stamp of each command (see module doc): the time of the reading it followed, plus
    the local time elapsed since that reading first arrived when the reading was a repeat."""
    t = np.asarray(t, dtype=float)
    if mono is None:
        return t.copy()
    mono = np.asarray(mono, dtype=float)
    first = np.maximum.accumulate(np.where(np.r_[True, np.diff(t) > 0], np.arange(len(t)), 0))
    return t + (mono - mono[first])


def on_grid(t: np.ndarray, x: np.ndarray, dt: float, t0: float | None = None,
            t1: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """x (n x m, sampled at increasing t with repeats allowed) linearly interpolated onto a uniform grid."""
    idx = unique_samples(t)
    t, x = np.asarray(t)[idx], np.asarray(x)[idx]
    t0 = float(t[0]) if t0 is None else t0
    t1 = float(t[-1]) if t1 is None else t1
    grid = t0 + dt * np.arange(int(math.floor((t1 - t0) / dt + 1e-9)) + 1)
    x2 = np.atleast_2d(x.T).T if x.ndim == 1 else x
    out = np.column_stack([np.interp(grid, t, x2[:, j]) for j in range(x2.shape[1])])
    return grid, out


def held_on_grid(ts: np.ndarray, x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Piecewise-constant signal (value x[k] from time ts[k] on) sampled at grid (before ts[0]: x[0]).
    A stamp within 1 us after a grid time counts as at it (the simulation's clock is a running sum)."""
    k = np.searchsorted(np.asarray(ts), np.asarray(grid) + 1e-6, side="right") - 1
    return np.asarray(x)[np.clip(k, 0, len(ts) - 1)]


# --------------------------------------------------------------------------------------------------
# The sensor at rest
# --------------------------------------------------------------------------------------------------
def _block_detrended(x: np.ndarray, n_block: int) -> np.ndarray:
    """x with a straight line removed in each block of n_block samples (drift out, noise kept)."""
    out = np.empty_like(x)
    for a in range(0, len(x), n_block):
        seg = x[a:a + n_block]
        if len(seg) < 3:
            out[a:a + n_block] = seg - seg.mean()
            continue
        s = np.arange(len(seg))
        out[a:a + n_block] = seg - np.polyval(np.polyfit(s, seg, 1), s)
    return out


def quantisation_step(x: np.ndarray, noise: float) -> tuple[float, float]:
    """(step, fraction of the changes that are whole multiples of it) of one axis: the smallest
    nonzero difference between readings; 0 when that is far below the noise (no visible resolution)."""
    d = np.abs(np.diff(x))
    d = d[d > 0]
    if len(d) == 0:
        return 0.0, 1.0
    q = float(np.min(d))
    if noise > 0 and q < 1e-3 * noise:
        return 0.0, 1.0
    r = d / q
    frac = float(np.mean(np.abs(r - np.round(r)) < 0.02))
    if frac < 0.9:  # the changes are not whole steps of it: no resolution visible
        return 0.0, frac
    return q, frac


def lowpass_psd_fit(f: np.ndarray, p: np.ndarray, fs: float) -> tuple[float, float]:
    """(bandwidth Hz, rms log residual) of a first-order discrete low-pass fitted to a noise PSD:
    p(f) = S0 a^2 / |1 - (1 - a) e^{-j 2 pi f / fs}|^2 (the sensor model's filter on white noise).
    0 Hz: no low-pass seen (a -> 1, white to Nyquist)."""
    sel = (f > 0) & (p > 0)
    f, lp = f[sel], np.log(p[sel])

    def model(a: float) -> np.ndarray:
        return 2 * np.log(a) - np.log(np.abs(1 - (1 - a) * np.exp(-2j * np.pi * f / fs)) ** 2)

    def cost(a: float) -> float:
        m = model(a)
        return float(np.mean((lp - m - np.mean(lp - m)) ** 2))

    res = optimize.minimize_scalar(cost, bounds=(1e-3, 1.0), method="bounded", options={"xatol": 1e-5})
    a = float(res.x)
    rms = math.sqrt(cost(a))
    if a > 0.97:
        return 0.0, rms
    return -math.log(1 - a) * fs / (2 * math.pi), rms


def sensor_at_rest(t: np.ndarray, wrench: np.ndarray, control_rate: float) -> dict:
    """Per axis of a wrench recorded at rest (arm still, tool in free space): noise std (N, N m; block-
    detrended, quantisation's q^2/12 removed), quantisation step, mean, drift slope (per s, with its
    standard error), random-walk drift (per sqrt(s), from block means), the sensor's own sample rate
    (from held samples) and a first-order bandwidth fitted to the noise spectrum."""
    t = np.asarray(t, dtype=float)
    w = np.asarray(wrench, dtype=float)
    idx = unique_samples(t)
    t, w = t[idx], w[idx]
    n = len(t)
    dt = 1.0 / control_rate
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    # the sensor's own clock: a slower sensor holds its sample (all six axes unchanged)
    same = np.all(np.diff(w, axis=0) == 0, axis=1) if n > 1 else np.zeros(0, dtype=bool)
    steps = np.diff(t) / dt if n > 1 else np.zeros(0)
    fresh = np.r_[True, ~same]
    rate = control_rate * (1.0 - float(np.sum(same)) / max(float(np.sum(np.round(steps))), 1.0))
    # samples of the sensor itself (drop the held ones) for noise and spectrum
    ws = w[fresh]
    ts = t[fresh]
    n_block = max(int(round(1.0 * rate)), 8)
    axes = []
    for j in range(6):
        x = ws[:, j]
        det = _block_detrended(x, n_block)
        std_raw = float(np.std(det, ddof=1)) if len(det) > 2 else float("nan")
        q, q_frac = quantisation_step(w[:, j], std_raw)
        std = math.sqrt(max(std_raw ** 2 - q ** 2 / 12.0, 0.0))
        A = np.column_stack([np.ones_like(ts), ts - ts.mean()])
        coef, *_ = np.linalg.lstsq(A, x, rcond=None)
        # the slope's error from the noise's correlation: blocks of 0.25 s as independent samples
        nb = max(int(duration / 0.25), 2)
        slope_se = std / max(duration, 1e-9) * math.sqrt(12.0 / nb) if duration > 0 else float("nan")
        # random walk: the variance of the change between consecutive 1 s block means, less the
        # part the white noise explains (its variance in a mean over the block's effective samples)
        means = np.array([x[a:a + n_block].mean() for a in range(0, len(x) - n_block + 1, n_block)])
        walk = float("nan")
        if len(means) >= 3:
            n_eff = n_block  # correlated (low-passed) noise: corrected below by the spectrum's bandwidth
            var_d = float(np.var(np.diff(means), ddof=1))
            tb = n_block / rate
            walk = math.sqrt(max(var_d - 2 * std ** 2 / n_eff, 0.0) / tb * 1.5)  # 1.5: block means of a walk
        axes.append(dict(noise=std, quant=q, quant_consistency=q_frac, mean=float(coef[0]),
                         slope=float(coef[1]), slope_se=slope_se, walk=walk))
    # spectrum of the force axes' noise (sample rate of the sensor's own stream)
    bw, fit_rms, f_psd, p_psd = 0.0, float("nan"), np.zeros(0), np.zeros(0)
    if len(ws) > 64:
        nper = min(512, len(ws) // 4)
        ps = []
        for j in range(3):
            f_psd, pj = signal.welch(_block_detrended(ws[:, j], n_block), fs=rate, nperseg=nper)
            ps.append(pj)
        p_psd = np.mean(ps, axis=0)
        bw, fit_rms = lowpass_psd_fit(f_psd, p_psd, rate)
    return dict(axes=axes, sample_rate_hz=rate, bandwidth_hz=bw, psd_fit_rms=fit_rms, duration_s=duration,
                n_samples=int(len(ws)), psd_f=f_psd, psd=p_psd)


# --------------------------------------------------------------------------------------------------
# Servo response
# --------------------------------------------------------------------------------------------------
def _crossing(t: np.ndarray, frac: np.ndarray, level: float = 0.5) -> float:
    """First time frac crosses level upwards (linear interpolation); NaN if never."""
    above = np.flatnonzero(frac >= level)
    if len(above) == 0:
        return float("nan")
    k = int(above[0])
    if k == 0:
        return float(t[0])
    f0, f1 = frac[k - 1], frac[k]
    return float(t[k - 1] + (level - f0) / (f1 - f0) * (t[k] - t[k - 1]))


def step_delays(t: np.ndarray, q: np.ndarray, ts_cmd: np.ndarray, cmd: np.ndarray,
                steps: list[tuple[int, int]]) -> np.ndarray:
    """Delay (s) of each step (rows) on each joint (columns). steps: (first, end) command indices of the
    recording, each window holding one step of the command from its level before `first` to its level
    at `end - 1`; the joint's rest level is the last reading before the window."""
    t, q, ts_cmd, cmd = (np.asarray(x, dtype=float) for x in (t, q, ts_cmd, cmd))
    idx = unique_samples(t)
    tu, qu = t[idx], q[idx]
    out = np.full((len(steps), q.shape[1]), np.nan)
    for i, (k0, k1) in enumerate(steps):
        k0 = max(k0, 1)
        c0, c1 = cmd[k0 - 1], cmd[k1 - 1]
        a, b = ts_cmd[k0], ts_cmd[k1 - 1]
        sel = (tu >= a) & (tu <= b)
        q_rest = q[k0]  # the reading the first command of the step followed
        for j in range(q.shape[1]):
            amp = c1[j] - c0[j]
            if abs(amp) < 1e-6:
                continue
            fc = (cmd[k0:k1, j] - c0[j]) / amp
            # the command's half-way time: the first command at or past half (a ramp's commands are held
            # between their stamps, so this is the ramp's mean time for a symmetric ramp)
            k = np.flatnonzero(fc >= 0.5 - 1e-9)
            t_cmd = float(ts_cmd[k0 + k[0]]) if len(k) else float("nan")
            t_act = _crossing(tu[sel], (qu[sel, j] - q_rest[j]) / amp)
            out[i, j] = t_act - t_cmd
    return out


def frequency_response(grid: np.ndarray, c: np.ndarray, y: np.ndarray, f_lo: float, f_hi: float,
                       n_bands: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """(band centres Hz, H: bands x joints, complex) of y against c on a uniform grid, from the
    ratio of band-summed cross- and auto-spectra over log-spaced bands in [f_lo, f_hi]."""
    dt = float(grid[1] - grid[0])
    cd = c - c.mean(axis=0)
    yd = y - y.mean(axis=0)
    win = signal.windows.tukey(len(grid), 0.1)[:, None]
    C = np.fft.rfft(cd * win, axis=0)
    Y = np.fft.rfft(yd * win, axis=0)
    f = np.fft.rfftfreq(len(grid), dt)
    edges = np.geomspace(f_lo, f_hi, n_bands + 1)
    fc, H = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (f >= a) & (f < b)
        if not np.any(sel):
            continue
        sxx = np.sum(np.abs(C[sel]) ** 2, axis=0)
        sxy = np.sum(Y[sel] * np.conj(C[sel]), axis=0)
        fc.append(math.sqrt(a * b))
        H.append(sxy / np.where(sxx > 0, sxx, np.nan))
    return np.array(fc), np.array(H)


def bandwidth_from_response(f: np.ndarray, H: np.ndarray) -> np.ndarray:
    """-3 dB frequency (Hz) per joint: where |H| first falls below 1/sqrt(2) of its mean over REF_BAND
    for good (log-frequency interpolation); NaN if it never does within f."""
    g = np.abs(H)
    ref_sel = (f >= REF_BAND[0]) & (f <= REF_BAND[1])
    if not np.any(ref_sel):
        ref_sel = np.arange(len(f)) < 2
    out = np.full(g.shape[1], np.nan)
    for j in range(g.shape[1]):
        gj = g[:, j] / np.nanmean(g[ref_sel, j])
        below = gj < 1 / math.sqrt(2)
        # the last band still above the level, followed only by bands below it
        above = np.flatnonzero(~below)
        if len(above) == 0 or above[-1] == len(f) - 1:
            continue
        k = int(above[-1])
        la, lb = math.log(f[k]), math.log(f[k + 1])
        ga, gb = gj[k], gj[k + 1]
        out[j] = math.exp(la + (ga - 1 / math.sqrt(2)) / (ga - gb) * (lb - la))
    return out


def apply_servo_model(q_ideal: np.ndarray, dt: float, T: float, tau: float) -> np.ndarray:
    """smooth_tau(delay_T(q_ideal)) on a uniform grid of step dt (s): fractional delay by linear
    interpolation (the first sample held before), then the discrete first-order smoothing of the
    ur-servoj model, y += a (x - y), a = 1 - exp(-dt / tau), started at the first sample."""
    n = len(q_ideal)
    s = np.arange(n) - T / dt
    k = np.clip(np.floor(s).astype(int), 0, n - 1)
    k1 = np.clip(k + 1, 0, n - 1)
    fr = np.clip(s - np.floor(s), 0, 1)[:, None]
    x = np.where((s < 0)[:, None], q_ideal[0], (1 - fr) * q_ideal[k] + fr * q_ideal[k1])
    if tau <= 1e-6:
        return x
    a = 1.0 - math.exp(-dt / tau)
    zi = signal.lfilter_zi([a], [1, -(1 - a)])
    return np.column_stack([signal.lfilter([a], [1, -(1 - a)], x[:, j], zi=zi * x[0, j])[0]
                            for j in range(x.shape[1])])


@dataclass(frozen=True)
class ServoFit:
    """delay_s T and smoothing tau_s (s) of the ur-servoj model on the ideal arm; rms_rad: residual;
    per_joint: (T, tau) fitted on each joint alone; rel_rms: the residual over the signal's rms."""

    delay_s: float
    tau_s: float
    rms_rad: float
    rel_rms: float
    per_joint: list[tuple[float, float]]
    delay_sigma: float
    tau_sigma: float


def fit_servo_model(q_ideal: np.ndarray, q_actual: np.ndarray, dt: float, upsample: int = 1) -> ServoFit:
    """Fit T, tau of actual = smooth_tau(delay_T(q_ideal)) by least squares (all joints, then each).
    q_ideal is sampled every dt (s), q_actual every upsample x dt (its sample k at q_ideal's k x upsample):
    a q_ideal at the physics step (1 ms) makes the model the simulation's own (delay line and smoothing
    updated every physics step)."""
    qi, qa = q_ideal - q_ideal[0], q_actual - q_actual[0]  # each from its own rest (a steady offset apart)
    n = min(len(qa), (len(qi) - 1) // upsample + 1)
    qa = qa[:n]

    def cost(p: np.ndarray, cols: slice | list[int]) -> float:
        T, ltau = p
        m = apply_servo_model(qi[:, cols], dt, max(T, 0.0), math.exp(ltau))[::upsample][:n]
        return float(np.sum((m - qa[:, cols]) ** 2))

    def solve(cols) -> np.ndarray:
        best = None
        for T0 in np.arange(0.0, 0.16, 0.004):
            for tau0 in (0.003, 0.01, 0.03, 0.08):
                c = cost(np.array([T0, math.log(tau0)]), cols)
                if best is None or c < best[0]:
                    best = (c, T0, tau0)
        r = optimize.minimize(cost, np.array([best[1], math.log(best[2])]), args=(cols,), method="Nelder-Mead",
                              options={"xatol": 1e-6, "fatol": 1e-16, "maxiter": 400})
        return r.x

    all_cols = list(range(qi.shape[1]))
    p = solve(all_cols)
    per = [solve([j]) for j in all_cols]
    T, tau = max(float(p[0]), 0.0), math.exp(float(p[1]))
    m = apply_servo_model(qi, dt, T, tau)[::upsample][:n]
    rms = float(np.sqrt(np.mean((m - qa) ** 2)))
    sig = float(np.sqrt(np.mean(qa ** 2))) or 1.0
    pj = [(max(float(x[0]), 0.0), math.exp(float(x[1]))) for x in per]
    Ts, taus = np.array([x[0] for x in pj]), np.array([x[1] for x in pj])
    return ServoFit(T, tau, rms, rms / sig, pj, float(np.std(Ts, ddof=1)) if len(Ts) > 1 else 0.0,
                    float(np.std(taus, ddof=1)) if len(taus) > 1 else 0.0)


def delay_cycles(delay_s: float, cycle_hz: float) -> tuple[int, list[str]]:
    """A fitted transport delay (s) as whole control-box cycles (0-20, the scenario's range), and a note
    when rounding moves it by more than a quarter cycle."""
    cycles = int(round(delay_s * cycle_hz))
    notes = []
    if abs(cycles / cycle_hz - delay_s) > 0.25 / cycle_hz:
        notes.append(f"delay {delay_s * 1e3:.1f} ms rounded to {cycles} cycles of {1e3 / cycle_hz:g} ms")
    return min(max(cycles, 0), 20), notes


# --------------------------------------------------------------------------------------------------
# Contact stiffness
# --------------------------------------------------------------------------------------------------
def fit_stiffness(depth: np.ndarray, force: np.ndarray, f_on: float) -> dict:
    """Stiffness and surface of F = k max(depth - d0, 0) (a hinge: free space, then a linear spring),
    least squares over all the samples given (choose them by where the arm was, not by the force, so
    that the noise does not bias the fit). depth along the tool axis towards the part (m), force
    compressive (N); f_on: a force clearly over the noise, for the first guess of d0. Returns k (N/m),
    d0 (m), their standard errors (from the Jacobian at the optimum), the rms (N) and the samples in
    contact (n)."""
    depth, force = np.asarray(depth, dtype=float), np.asarray(force, dtype=float)
    nan = float("nan")
    bad = dict(k=nan, d0=nan, k_se=nan, d0_se=nan, rms=nan, n=0)
    if len(depth) < 10 or not np.any(force > f_on):
        return bad
    # first guess: the shallowest depth where a smoothed force passes f_on; k from the deepest samples
    sm = np.convolve(force, np.ones(9) / 9, mode="same")
    d_on = float(np.min(depth[sm > f_on])) if np.any(sm > f_on) else float(np.max(depth))
    deep = depth > np.percentile(depth, 90)
    k0 = max(float(np.mean(force[deep])) / max(float(np.mean(depth[deep])) - d_on, 1e-5), 1.0)
    d00 = d_on - f_on / k0

    def resid(p: np.ndarray) -> np.ndarray:
        return p[0] * 1e4 * np.maximum(depth - p[1], 0.0) - force

    r = optimize.least_squares(resid, np.array([k0 / 1e4, d00]), x_scale=np.array([k0 / 1e4, 1e-4]), method="lm")
    k, d0 = float(r.x[0] * 1e4), float(r.x[1])
    res = r.fun
    n_in = int(np.sum(depth > d0))
    dof = max(len(depth) - 2, 1)
    s2 = float(res @ res) / dof
    try:
        cov = s2 * np.linalg.inv(r.jac.T @ r.jac)
        k_se, d0_se = math.sqrt(cov[0, 0]) * 1e4, math.sqrt(cov[1, 1])
    except np.linalg.LinAlgError:
        k_se = d0_se = nan
    if n_in < 5:
        return bad
    return dict(k=k, d0=d0, k_se=k_se, d0_se=d0_se, rms=math.sqrt(s2), n=n_in)


# --------------------------------------------------------------------------------------------------
# Tool load (gravity compensation parameters)
# --------------------------------------------------------------------------------------------------
def fit_tool_load(R_ws: list[np.ndarray], wrench: list[np.ndarray], g_z: float = -9.81) -> dict | None:
    """Mass, centre of mass and sensor bias from the mean raw reading at a few static poses.

    R_ws: rotation world <- sensor at each pose; wrench: the mean raw reading there ([F; T], N and N m,
    sensor frame); gravity is g_z (m/s^2) along world z. The model (cfpc_mj.robot.estimator's
    GravityCompensator): reading = b - [m g_s; c x (m g_s)] with g_s = R^T (0, 0, g_z), linear in the
    unknowns: F = b_F - m g_s, T = b_T + [g_s]x u with u = m c. Two least-squares fits (forces: m, b_F;
    torques: u, b_T), standard errors from the residuals. Returns mass (kg), com (m, sensor frame), bias
    (6), their standard errors, the residual rms (N, N m) and the smallest singular value of each design
    relative to its largest (cond: < ~0.05 means the poses barely turn gravity in the sensor frame). None
    with fewer than three poses, or poses whose gravity directions do not determine the fit."""
    if len(R_ws) < 3 or len(R_ws) != len(wrench):
        return None
    gs = [np.asarray(R, dtype=float).T @ np.array([0.0, 0.0, g_z]) for R in R_ws]
    W = np.array(wrench, dtype=float)
    eye = np.eye(3)
    A_f = np.vstack([np.column_stack([-g, eye]) for g in gs])  # rows: 3 per pose; x = [m, b_F]
    A_t = np.vstack([np.hstack([_skew(g), eye]) for g in gs])  # x = [u, b_T]
    out = {}
    for key, A, y in (("f", A_f, W[:, :3].ravel()), ("t", A_t, W[:, 3:].ravel())):
        sv = np.linalg.svd(A, compute_uv=False)
        if sv[-1] < 1e-6 * sv[0]:
            return None
        x, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = y - A @ x
        dof = len(y) - A.shape[1]
        s2 = float(r @ r) / dof if dof > 0 else float("nan")
        se = np.sqrt(np.maximum(np.diag(s2 * np.linalg.inv(A.T @ A)), 0.0))
        out[key] = (x, se, math.sqrt(s2) if math.isfinite(s2) else float("nan"), float(sv[-1] / sv[0]))
    (xf, sef, rms_f, cond_f), (xt, set_, rms_t, cond_t) = out["f"], out["t"]
    m, m_se = float(xf[0]), float(sef[0])
    if m <= 0:
        return None
    com = xt[:3] / m
    com_se = np.sqrt((set_[:3] / m) ** 2 + (com * m_se / m) ** 2)
    return dict(mass=m, mass_se=m_se, com=com.tolist(), com_se=com_se.tolist(),
                bias=[*xf[1:].tolist(), *xt[3:].tolist()], bias_se=[*sef[1:].tolist(), *set_[3:].tolist()],
                rms_force=rms_f, rms_torque=rms_t, cond=min(cond_f, cond_t), n_poses=len(R_ws))


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x: _skew(v) @ u == cross(v, u)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


__all__ = ["Figure", "ServoFit", "apply_servo_model", "bandwidth_from_response", "command_stamps", "confidence",
           "delay_cycles", "fit_servo_model", "fit_stiffness", "fit_tool_load", "frequency_response", "held_on_grid",
           "lowpass_psd_fit", "on_grid", "quantisation_step", "sensor_at_rest", "step_delays",
           "unique_samples"]
