"""`cfpc-bench report`: the paper's evaluation reproduced end to end, as Markdown with PNG figures.

Sections of `report.md` (everything is computed by this module from fresh simulation runs):
  1. Simulations on plane, slope, curved, stepped and the paper's complex surface with the variable force profile
     (Figures 4-6 style, via viz.plots.plot_runs).
  2. Constant and variable force tracking: HFPC (careful baseline, bumpless), CFPC and the naive HFPC
     baseline (force law running from t = 0 around the nominal surface), clearly labelled.
  3. Grinding at 10 N (plane, constant profile) through the removal model of grinding.py: Ra before,
     after HFPC and after CFPC, against the paper's 0.49 / 0.059 / 0.031 um.
  4. Stability map of the adaptive impedance law: beta swept as multiples of the eq. 33 bound for a
     few k_e; each run classified stable / unstable from its trace; measured vs predicted.
  5. Ablation: binary vs weighted selection x fixed vs adaptive impedance.
  6. Sensitivity of CFPC to f_lim, lam, k_e (two orders of magnitude), surface offset, sensor noise and
     control rate: where does "no overshoot" (< 2% on the true force) stop holding.
  7. The paper's claims, our numbers, holds or not (about the presets only).
  8. Overshoot against settling time, each preset's adaptation rate scaled.
  9+. With `candidates` (`cfpc-bench report --controller SPEC`, repeatable): each candidate controller
     against the baselines (bench.DEFAULT_CONTROLLERS) on the report's surfaces in both worlds.

Every run is a `ReportCase`, a bench.Case (scenario, profile, controller spec, seed, duration,
controller parameters) with the report's extras (dotted-path scenario overrides, save the trace, run
the grinding model), run by bench.execute on the shared spawn pool through case.run_case, the one
build -> run -> metrics path of every command; ReportCase's hooks add the trace features, the grinding
model and the saved trace, computed in the worker. Units: N, m,
s, Hz; overshoot in % of the desired force at contact, on the TRUE contact force smoothed over 20 ms
(metrics.py).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cfpc_mj.controllers.presets import label as preset_label
from cfpc_mj.controllers.presets import the_one, with_role
from cfpc_mj.experiments.bench import DEFAULT_CONTROLLERS, execute
from cfpc_mj.experiments.case import Case, CaseResult, build_controller, build_scenario, with_overrides
from cfpc_mj.experiments.store import ResultStore
from cfpc_mj.outputs import atomic_savefig, atomic_write_json, atomic_write_text, file_slug

SURFACES = ("plane", "slope", "curved", "stepped", "complex")
#: The presets the paper's evaluation is about (sections 1-8 and the claims table): the careful HFPC
#: baseline, the proposed CFPC and the naive HFPC baseline, picked from the preset table by their roles
#: (controllers/presets.py; no controller is named here); a candidate's section compares with
#: bench.DEFAULT_CONTROLLERS instead.
CAREFUL, PROPOSED, NAIVE = the_one("paper-careful"), the_one("paper-proposed"), the_one("paper-naive")
#: Section 9, "CFPC against UR's force_mode": the proposed CFPC and the project's CFPC for a real UR's world
#: against UR's own force_mode presets (roles in controllers/presets.py).
FORCE_MODE_SECTION = (PROPOSED, *with_role("real-world"), *with_role("force-mode"))
PAPER_PRESETS = (CAREFUL, PROPOSED, NAIVE)
PAPER_RA = {"before": 0.49, CAREFUL: 0.059, PROPOSED: 0.031}  #: um, the paper's grinding result
NO_OVERSHOOT_PCT = 2.0  #: the "no overshoot" criterion on the true force (%)
OSC_THRESHOLD = 0.2  #: stability map: peak-to-peak of the true force over the last 1 s > this x f_d


def _label(controller: str) -> str:
    """A controller's label in the tables: the preset table's label, else its name as given."""
    return preset_label(controller)


# -- cases -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReportCase(Case):
    """One closed-loop run of the report: a bench.Case (surface = built-in scenario, profile,
    controller spec, seed = sensor-noise seed and the plate's roughness seed when grinding, duration
    in simulated s, params = the controller's parameter overrides as (key, value) pairs) plus what
    the report needs beyond bench:

    name: the run's key in the report (unique; e.g. 'track/plane/constant/hfpc');
    scenario: dotted-path overrides of the scenario, e.g. (("surface.k_e", 1e5), ("path.dwell", 2.5));
    save: write the trace to runs_dir/name; grind: run grinding.py's removal model on the trace;
    runs_dir: the folder for saved traces (None: nothing saved)."""

    name: str = ""
    scenario: tuple[tuple[str, Any], ...] = ()
    save: bool = False
    grind: bool = False
    runs_dir: str | None = None

    @property
    def cell(self) -> str:
        """The run's key in the report (one run per key: the report has no seed aggregation)."""
        return self.name

    @property
    def key(self) -> str:
        return self.name

    # -- case.run_case's hooks: the dotted scenario overrides, then features, grinding and the saved trace --
    def make_scenario(self):
        return build_report_scenario(self)

    def result(self, res, metrics, spec, scn, options: dict[str, Any]) -> ReportResult:
        params = spec.params()
        out = ReportResult(self, metrics.status, res.reason or metrics.status_reason, asdict(metrics),
                           feat=_features(res.trace), ctrl_params=asdict(params) if is_dataclass(params) else {})
        if self.grind:
            from cfpc_mj.analysis.grinding import grind

            g = grind(res.trace, seed=self.seed)
            step = 10  # the form-level depth is smooth over 2.5 mm: 100 um samples are plenty
            mid = 0.5 * (g.eval_range[0] + g.eval_range[1])
            ex = np.abs(g.s - mid) <= 1.0e-3  # 2 mm excerpt of the profile, full resolution
            out.grinding = {**g.summary(), "s": g.s[::step], "depth": g.depth[::step],
                            "s_ex": g.s[ex], "z0_ex": g.z_initial[ex], "z_ex": g.z_final[ex]}
        if self.save and self.runs_dir:
            res.trace.save(Path(self.runs_dir) / self.name)
        return out

    def failed(self, reason: str, wall_time: float, scn=None) -> ReportResult:
        return ReportResult(self, "failed", reason, None, wall_time)

    @property
    def run_id(self) -> tuple:
        """What determines the run's numbers (everything but its name and outputs): two cases with the
        same run_id give the same metrics, so a section may reuse another section's run."""
        return (self.surface, self.profile, self.controller, self.seed, self.duration, self.param, self.value,
                self.params, self.controller_config, tuple(sorted(self.scenario)))


@dataclass
class ReportResult(CaseResult):
    """A bench.CaseResult plus the report's per-run extras computed in the worker: feat (trace features,
    see `_features`), grinding (summary and profiles, or None), ctrl_params (the controller's
    parameters as a dict, {} for one without a parameter dataclass)."""

    feat: dict[str, float] = field(default_factory=dict)
    grinding: dict[str, Any] | None = None
    ctrl_params: dict[str, Any] = field(default_factory=dict)


def build_report_scenario(case: ReportCase):
    """The case's scenario: case.build_scenario (scenario, seed, duration) with the report's dotted
    overrides applied and validated."""
    return with_overrides(build_scenario(case), case.scenario)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or len(x) < n:
        return x
    return np.convolve(x, np.ones(n) / n, mode="same")


def _features(trace) -> dict[str, float]:
    """Trace features the report needs beyond metrics.py.

    s_jump: largest per-tick change of the force-axis selection weight after contact (1 = a hard
    switch; NaN for a controller without an `s_w` channel); osc_pp_last: peak-to-peak of the true
    force (20 ms smoothed, N) over the last 1 s before the traverse (or the trace's end); f_d_last:
    desired force there (N); t_detect: when the contact detector latched (s, NaN if never); t_touch:
    first true force > 1 N (s, NaN if never); false_contact: 1 if the detector latched more than
    50 ms before the tool touched (noise or the sensor's inertial transient in free space), else 0."""
    t = trace["t"]
    nan = float("nan")
    if len(t) < 3:
        return {"s_jump": nan, "osc_pp_last": nan, "f_d_last": nan, "t_detect": nan, "t_touch": nan,
                "false_contact": 0.0}
    dt = float(np.median(np.diff(t)))
    f = _smooth(np.nan_to_num(trace["f_true"]), max(1, int(round(0.02 / dt))))
    s_jump = nan
    if trace.has("s_w"):
        ds = np.abs(np.diff(trace["s_w"][:, 2]))
        s_jump = float(np.nanmax(ds)) if np.any(np.isfinite(ds)) else nan
    t_tr = trace.meta.get("t_traverse_start", float("nan"))
    t_end = t_tr if (t_tr is not None and np.isfinite(t_tr) and t_tr <= t[-1]) else t[-1]
    win = (t >= t_end - 1.0) & (t < t_end)
    on = np.nonzero(f > 1.0)[0]
    if len(on):
        win &= t >= t[on[0]]
    osc = float(np.ptp(f[win])) if np.count_nonzero(win) > 1 else float("nan")
    f_d_last = float(np.nanmean(trace["f_des"][win])) if np.any(win) else nan
    det = np.nonzero(np.nan_to_num(trace["contact"]) > 0.5)[0]
    t_detect = float(t[det[0]]) if len(det) else nan
    t_touch = float(t[on[0]]) if len(on) else nan
    false_contact = len(det) > 0 and (not len(on) or t_detect < t_touch - 0.05)
    return {"s_jump": s_jump, "osc_pp_last": osc, "f_d_last": f_d_last, "t_detect": t_detect,
            "t_touch": t_touch, "false_contact": float(false_contact)}


def run_cases(cases: Sequence[ReportCase], jobs: int = 2,
              progress: Callable[[int, int, CaseResult], None] | None = None,
              done: dict[str, CaseResult] | None = None, store: ResultStore | None = None) -> dict[str, CaseResult]:
    """Run every case through bench.execute (the shared spawn pool of `jobs` workers; in-process when
    jobs <= 1) with case.run_case; results by case name, filled into `done` as they finish (so that a
    caller keeps them when Ctrl-C interrupts) and appended to `store` (the pickle ResultStore, see
    `read_cache`) when given. Cases already in `done` are not run again. A worker that died gives the
    case's failed result (no features)."""
    done = {} if done is None else done
    total = len(cases)
    todo = [c for c in cases if c.key not in done]

    def record(r: CaseResult) -> None:
        done[r.case.key] = r
        if progress:
            progress(len(done), total, r)

    execute(todo, jobs=jobs, store=store, on_result=record)
    return done


def read_cache(store: ResultStore, cases: Sequence[ReportCase]) -> dict[str, CaseResult]:
    """The results in a report's store that --resume can keep: those of a case of this plan with the
    very same settings, whose saved trace (if the case saves one) is still there. A record cut short by a
    kill ends the reading; a record of another plan or code is skipped (it is run again)."""
    want = {c.key: c for c in cases}
    kept: dict[str, CaseResult] = {}
    for r in store.read():
        case = want.get(getattr(getattr(r, "case", None), "key", None))
        if case is None or r.case != case:
            continue
        if case.save and case.runs_dir and r.status != "failed" and \
                not (Path(case.runs_dir) / case.name / "trace.npz").exists():
            continue
        kept[case.key] = r
    return kept


# -- the plan ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Plan:
    """What the report runs. Durations in simulated s; seeds: grinding seeds (paired per controller)."""

    surfaces: tuple[str, ...] = SURFACES
    duration: float | None = None  # None: the scenario's (11 s)
    s_end: float | None = None  # None: the scenario's traverse end (m); shorter keeps a short run's pass whole
    short: float = 5.0  # engagement-only runs (stability, sensitivity)
    grind_seeds: tuple[int, ...] = (0, 1, 2)
    stab_k_e: tuple[float, ...] = (5.0e3, 2.0e4, 1.0e5)
    stab_mult: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2, 0.4, 1.0, 1.5)
    ablation_surfaces: tuple[str, ...] = SURFACES
    front_k_e: tuple[float, ...] = (5.0e3, 2.0e4, 1.0e5)
    front_scale: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0)
    sens: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "f_lim": (2.5, 5.0, 10.0, 15.0, 20.0),
        "lam": (0.3, 1.0, 3.0, 10.0),
        "k_e": (2.0e3, 5.0e3, 2.0e4, 1.0e5, 2.0e5),
        "offset": (-0.008, -0.004, 0.0, 0.004, 0.008),
        "noise": (0.0, 0.2, 0.5, 1.0),
        "control_rate": (125.0, 500.0),
        "approach_speed": (0.005, 0.01, 0.02, 0.03, 0.05),
    })

    @classmethod
    def quick(cls) -> Plan:
        """Every sweep shrunk: plane only, short runs, two points per axis (a smoke test, < 60 s)."""
        return cls(surfaces=("plane",), duration=6.0, s_end=-0.03, short=4.5, grind_seeds=(0,), stab_k_e=(2.0e4,),
                   stab_mult=(0.2, 1.5), ablation_surfaces=("plane",), front_k_e=(2.0e4,), front_scale=(1.0, 4.0),
                   sens={"f_lim": (5.0, 20.0), "k_e": (5.0e3, 1.0e5), "control_rate": (125.0, 500.0)})


def _s_end(s_end: float | None) -> tuple[tuple[str, float], ...]:
    """Scenario overrides ending the traverse at s_end (m; None: the scenario's), so that a shortened
    run keeps its pass whole."""
    return () if s_end is None else (("path.s_end", s_end),)


def _sens_case(param: str, value: float, ctrl: str, short: float) -> ReportCase:
    """A sensitivity run on the plane (constant 10 N): one parameter changed from the scenario's."""
    scen: list[tuple[str, float]] = []
    cpar: tuple[tuple[str, float], ...] = ()
    offset, speed = -0.004, 0.01  # plane.yaml's; contact comes at (start_height - offset) / speed
    if param in ("f_lim", "lam"):
        cpar = ((param, value),)
    elif param == "k_e":
        scen.append(("surface.k_e", value))
    elif param == "offset":
        scen.append(("surface.offset", value))
        offset = value
    elif param == "noise":  # torque noise scaled in proportion to the force noise
        scen += [("sensor.noise_force", value), ("sensor.noise_torque", 0.005 * value / 0.2)]
    elif param == "control_rate":
        scen.append(("timing.control_rate", value))
    elif param == "approach_speed":
        scen.append(("path.approach_speed", value))
        speed = value
    elif param == "rate125_slow":  # the study's advice: at 125 Hz approach at 7.5 mm/s
        scen += [("timing.control_rate", 125.0), ("path.approach_speed", value)]
        speed = value
    # engagement only: until shortly after the traverse starts (1.5 s dwell), never shorter than `short`
    duration = max(short, (0.02 - offset) / speed + 1.5 + 0.8)
    return ReportCase("plane", "constant", ctrl, 0, round(duration, 3), params=cpar,
                      name=f"sens/{param}={value:g}/{ctrl}", scenario=tuple(scen))


def _beta_case(case: ReportCase, mult: float | None = None, scale: float | None = None) -> ReportCase:
    """The case with the controller's beta set to `mult` x the eq. 33 bound for the case's k_e and
    control rate (stability map) or `scale` x the preset's own beta (overshoot-settling front)."""
    from cfpc_mj.controllers.impedance import beta_max

    scn = build_report_scenario(case)
    imp = build_controller(case, scn).params().impedance
    if mult is not None:
        beta = mult * beta_max(imp.m, imp.b, imp.k, scn.surface.k_e, 1.0 / scn.timing.control_rate)
    else:
        beta = float(scale) * imp.beta
    return dataclasses.replace(case, params=(*case.params, ("beta", beta)))


def _ablation_params(selection: str, force_law: str) -> tuple[tuple[str, Any], ...]:
    """Controller overrides for a selection x force-law ablation (controller.compose's rule: a
    fixed-impedance law has beta = 0)."""
    return (("selection", selection), ("force_law", force_law)) + ((("beta", 0.0),) if force_law == "impedance"
                                                                     else ())


def candidate_surfaces(plan: Plan) -> tuple[str, ...]:
    """The scenarios of the 'candidate against the baselines' section: the report's surfaces that have
    a UR5e-world variant, each in both worlds (the paper's idealised one and `<surface>-ur5e`)."""
    from cfpc_mj.scene.scenario import builtin_names

    names = set(builtin_names())
    return tuple(x for s in plan.surfaces if f"{s}-ur5e" in names for x in (s, f"{s}-ur5e"))


def _vs_case(plan: Plan, surface: str, controller: str) -> ReportCase:
    """One run of the candidate section: `controller` on `surface`, constant profile, seed 0, the
    plan's duration and traverse end (so the paper-world baselines are the tracking section's runs)."""
    return ReportCase(surface, "constant", controller, 0, plan.duration, name=f"vs/{surface}/{controller}",
                      scenario=_s_end(plan.s_end))


def plan_cases(plan: Plan, candidates: Sequence[str] = (), runs_dir: Path | str | None = None) -> list[ReportCase]:
    """Every case of the report (names unique; a run another section already has is not repeated; the
    longest first keeps the pool busy). candidates: controller specs for the candidate section (its
    baselines are bench's default controllers); runs_dir: where saved traces go."""
    rd = str(runs_dir) if runs_dir is not None else None
    cases: list[ReportCase] = []
    for surf in plan.surfaces:
        for prof in ("constant", "variable"):
            for c in (CAREFUL, PROPOSED, NAIVE):
                cases.append(ReportCase(surf, prof, c, 0, plan.duration, name=f"track/{surf}/{prof}/{c}",
                                        scenario=_s_end(plan.s_end),
                                        save=(prof == "variable" and c != NAIVE)
                                        or (prof == "constant" and c in FORCE_MODE_SECTION),
                                        grind=(surf == "plane" and prof == "constant"), runs_dir=rd))
    for seed in plan.grind_seeds:
        if seed == 0 and "plane" in plan.surfaces:
            continue  # seed 0 is the tracking run above
        for c in (CAREFUL, PROPOSED):
            cases.append(ReportCase("plane", "constant", c, seed, plan.duration, name=f"grind/seed{seed}/{c}",
                                    scenario=_s_end(plan.s_end), grind=True))
    for surf in plan.ablation_surfaces:
        for sel in ("binary", "weighted"):
            for law in ("impedance", "adaptive"):
                cases.append(ReportCase(surf, "constant", PROPOSED, 0, plan.duration,
                                        params=_ablation_params(sel, law), name=f"abl/{surf}/{sel}+{law}"))
    for k_e in plan.stab_k_e:
        for mult in plan.stab_mult:
            # the law alone after contact (binary selection, CFPC's m, b, k); a longer dwell to watch it
            base = ReportCase("plane", "constant", PROPOSED, 0, plan.short + 1.0,
                              params=(("selection", "binary"),), name=f"stab/k_e={k_e:g}/x{mult:g}",
                              scenario=(("surface.k_e", k_e), ("path.dwell", 2.5)))
            cases.append(_beta_case(base, mult=mult))
    for k_e in plan.front_k_e:
        for c in (CAREFUL, PROPOSED):
            for scale in plan.front_scale:
                # each preset's own law with its adaptation rate scaled: overshoot against settling time
                base = ReportCase("plane", "constant", c, 0, 6.5, name=f"front/k_e={k_e:g}/{c}/x{scale:g}",
                                  scenario=(("surface.k_e", k_e), ("path.dwell", 3.0)))
                cases.append(_beta_case(base, scale=scale))
    for param, values in plan.sens.items():
        ctrls = (PROPOSED,) if param in ("f_lim", "lam") else (PROPOSED, CAREFUL)
        for v in values:
            for c in ctrls:
                cases.append(_sens_case(param, v, c, plan.short))
    if "control_rate" in plan.sens:
        for c in (PROPOSED, CAREFUL):
            cases.append(_sens_case("rate125_slow", 0.0075, c, plan.short + 1.0))
    have = {c.run_id for c in cases}
    for surf in candidate_surfaces(plan):  # section 9: traces saved for its force figure
        for c in FORCE_MODE_SECTION:
            vs = dataclasses.replace(_vs_case(plan, surf, c), save=True, runs_dir=rd)
            if vs.run_id not in have:
                cases.append(vs)
                have.add(vs.run_id)
    if candidates:
        for surf in candidate_surfaces(plan):
            for c in dict.fromkeys((*DEFAULT_CONTROLLERS, *candidates)):
                vs = _vs_case(plan, surf, c)
                if vs.run_id not in have:
                    cases.append(vs)
                    have.add(vs.run_id)
    return cases


# -- formatting --------------------------------------------------------------------------------------
def _save_figure(fig: Any, out: Path, name: str, dpi: int) -> None:
    """Write a matplotlib figure to out/fig/name and close it."""
    import matplotlib.pyplot as plt

    (out / "fig").mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, out / "fig" / name, dpi=dpi)
    plt.close(fig)


def _f(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def _cell(x: float, digits: int) -> str:
    """A number with `digits` decimals (0: an integer), 'n/a' when undefined."""
    if not math.isfinite(x):
        return "n/a"
    return str(int(x)) if digits == 0 else f"{x:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _m(r: CaseResult | None, key: str) -> float:
    if r is None or not r.metrics:
        return float("nan")
    v = r.metrics.get(key)
    return float("nan") if v is None else float(v)


def _feat(r: CaseResult | None, key: str) -> float:
    """A trace feature of a run (see `_features`); NaN when the run has none (missing, or its worker died)."""
    return float(getattr(r, "feat", {}).get(key, float("nan"))) if r is not None else float("nan")


def _short(reason: str, limit: int = 90) -> str:
    """A reason for a table cell: its whole clauses ('; '-separated) that fit in `limit` characters, or its
    start cut at a word with an ellipsis (never a sentence cut before its number)."""
    out = ""
    for part in reason.split("; "):
        nxt = f"{out}; {part}" if out else part
        if len(nxt) > limit:
            break
        out = nxt
    if out:
        return out + ("; …" if len(out) < len(reason) else "")
    return reason[:limit].rsplit(" ", 1)[0] + " …"


def _status(r: CaseResult | None) -> str:
    if r is None:
        return "missing"
    txt = r.status if not r.reason else f"{r.status} ({_short(r.reason)})"
    if _feat(r, "false_contact") > 0:
        touch = _feat(r, "t_touch")
        txt += (f"; false contact detection at {_feat(r, 't_detect'):.2f} s, true contact "
                + (f"at {touch:.2f} s" if math.isfinite(touch) else "never"))
    return txt


def _no_overshoot(r: CaseResult | None) -> bool:
    return (r is not None and r.status == "ok" and not _feat(r, "false_contact") > 0
            and _m(r, "overshoot_pct") < NO_OVERSHOOT_PCT)


def _unstable(r: CaseResult) -> bool:
    """Stability map's classification: the run stopped unstable/failed, lost contact, or the true force
    oscillates more than OSC_THRESHOLD x f_d peak-to-peak over the last second of the dwell."""
    if r.status != "ok":
        return True
    if _m(r, "contact_losses") > 0:
        return True
    osc, fd = _feat(r, "osc_pp_last"), _feat(r, "f_d_last")
    return not math.isfinite(osc) or osc > OSC_THRESHOLD * max(fd, 1.0)


# -- sections ----------------------------------------------------------------------------------------
def _sec_simulations(res: dict[str, CaseResult], plan: Plan, out: Path) -> str:
    from cfpc_mj.viz.plots import plot_runs

    lines = ["## 1. Simulations with the variable force profile (Figures 4-6 style)", "",
             "Each surface, HFPC (careful baseline) and CFPC, variable desired force. Figures: force "
             "tracking (measured, filtered force f_meas and f_des), position tracking, selection weight "
             "and adaptive terms (plot_runs).", ""]
    for surf in plan.surfaces:
        dirs = [out / "runs" / f"track/{surf}/variable/{c}" for c in (CAREFUL, PROPOSED)]
        dirs = [d for d in dirs if (d / "trace.npz").exists()]
        if not dirs:
            lines.append(f"- {surf}: no saved runs")
            continue
        figs = plot_runs(dirs, out / "fig" / surf)
        lines.append(f"### {surf}")
        lines.append("")
        lines += [f"![{surf} {p.stem}](fig/{surf}/{p.name})" for p in figs]
        lines.append("")
    return "\n".join(lines)


TRACK_COLS = (("overshoot_pct", "overshoot % (true)", 2), ("overshoot_measured_pct", "overshoot % (F/T)", 2),
              ("peak_force_n", "peak N", 1), ("settling_time", "settling s", 2),
              ("steady_state_error", "sse N", 3), ("rmse_traverse", "RMSE traverse N", 3),
              ("max_abs_error_traverse", "max err traverse N", 2), ("contact_losses", "losses", 0))


def _sec_tracking(res: dict[str, CaseResult], plan: Plan) -> str:
    lines = ["## 2. Constant and variable force tracking", "",
             "Overshoot on the true contact force (20 ms moving average) in the engagement window "
             "(first contact to traverse start), in % of the desired force at contact; the F/T-based "
             "figure beside it. `hfpc-naive` is the naive baseline (force law running from t = 0 around "
             "the nominal surface), shown for reference, not as the comparison. Seed 0.", ""]
    for prof in ("constant", "variable"):
        rows = []
        for surf in plan.surfaces:
            for c in (CAREFUL, PROPOSED, NAIVE):
                r = res.get(f"track/{surf}/{prof}/{c}")
                rows.append([surf, _label(c)] + [_cell(_m(r, k), d) for k, _, d in TRACK_COLS]
                            + [_status(r)])
        lines += [f"### {prof} profile", "", _table(["surface", "controller"] + [h for _, h, _ in TRACK_COLS]
                                                    + ["status"], rows), ""]
    return "\n".join(lines)


def _grind_rows(res: dict[str, CaseResult], plan: Plan) -> dict[str, list[dict[str, Any]]]:
    by: dict[str, list[dict[str, Any]]] = {c: [] for c in PAPER_PRESETS}
    for c in by:
        for seed in plan.grind_seeds:
            key = f"track/plane/constant/{c}" if seed == 0 else f"grind/seed{seed}/{c}"
            r = res.get(key)
            if r is not None and r.grinding is not None:
                by[c].append({**r.grinding, "status": r.status, "seed": seed})
    return by


def _mean(vals: Sequence[float]) -> float:
    v = [x for x in vals if math.isfinite(x)]
    return float(np.mean(v)) if v else float("nan")


def _sec_grinding(res: dict[str, CaseResult], plan: Plan, out: Path) -> tuple[str, dict[str, float]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = _grind_rows(res, plan)
    from cfpc_mj.analysis.grinding import GrindingParams
    from cfpc_mj.scene.scenario import load_scenario

    gp = GrindingParams.from_scenario(load_scenario("plane").model_dump())
    rows = []
    for c, recs in by.items():
        for g in recs:
            rows.append([_label(c), str(g["seed"]), g["status"], _f(g["ra_before"], 3),
                         _f(g["ra_after"], 4), _f(g["removed_mean"], 3), _f(g["removed_std"], 3),
                         _f(g["removed_min"], 3), _f(g["removed_max"], 3), _f(g["depth_variation"], 3),
                         _f(g["entry_dimple_depth"], 1)])
    summary = {"ra_before": _mean([g["ra_before"] for g in by[PROPOSED] + by[CAREFUL]]),
               "ra_hfpc": _mean([g["ra_after"] for g in by[CAREFUL]]),
               "ra_cfpc": _mean([g["ra_after"] for g in by[PROPOSED]]),
               "dv_hfpc": _mean([g["depth_variation"] for g in by[CAREFUL]]),
               "dv_cfpc": _mean([g["depth_variation"] for g in by[PROPOSED]]),
               "dimple_hfpc": _mean([g["entry_dimple_depth"] for g in by[CAREFUL]]),
               "dimple_cfpc": _mean([g["entry_dimple_depth"] for g in by[PROPOSED]])}
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 6.5))
    for i, c in enumerate((CAREFUL, PROPOSED)):
        if not by[c]:
            continue
        g = by[c][0]
        axes[0].plot(np.asarray(g["s"]) * 1e3, np.asarray(g["depth"]) * 1e6, color=f"C{i}",
                     ls="-" if i == 0 else "--", label=f"{c.upper()} seed {g['seed']}")
        if i == 0:
            axes[1].plot((np.asarray(g["s_ex"]) - g["s_ex"][0]) * 1e3, np.asarray(g["z0_ex"]) * 1e6, "k-",
                         lw=0.8, alpha=0.6, label="initial")
        axes[1].plot((np.asarray(g["s_ex"]) - g["s_ex"][0]) * 1e3, np.asarray(g["z_ex"]) * 1e6,
                     color=f"C{i}", ls="-" if i == 0 else "--", lw=1.0, label=f"after {c.upper()}")
    if by[PROPOSED]:
        e0, e1 = by[PROPOSED][0]["eval_s0"], by[PROPOSED][0]["eval_s1"]
        for x in (e0, e1):
            axes[0].axvline(x * 1e3, color="grey", ls=":", lw=1)
    axes[0].set(xlabel="path coordinate s (mm)", ylabel="removed depth, form level (um)",
                title="Grinding model: removed depth along the path (dotted: evaluation region)")
    axes[0].set_yscale("symlog", linthresh=2.0)
    axes[1].set(xlabel="s within a 2 mm excerpt mid-path (mm)", ylabel="profile height (um)",
                title="Profile before and after (same plate seed)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save_figure(fig, out, "grinding.png", dpi=120)
    lines = ["## 3. Grinding at 10 N (removal model)", "",
             "Plane, constant 10 N profile, one pass; removal computed from each run's true contact force by "
             "grinding.py (Preston's law on a rigid flat patch over a Winkler layer; a model, not a "
             f"measurement). Parameters: k_p {gp.k_p:g} 1/Pa, {gp.spindle_rpm:g} rpm at r_eff "
             f"{gp.r_eff * 1e3:g} mm ({gp.surface_speed:.2f} m/s), patch {gp.patch_len * 1e3:g} x "
             f"{gp.patch_width * 1e3:g} mm, k_winkler {gp.k_winkler:g} Pa/m, dx {gp.dx * 1e6:g} um, "
             f"Ra cutoff {gp.ra_cutoff * 1e3:g} mm, initial Ra {gp.ra_initial * 1e6:g} um (seeded). Depths "
             "and Ra over the evaluation region (clear of the dwell's entry dimple); the entry dimple is "
             "the deepest cut, at the dwell point.", "",
             _table(["controller", "seed", "status", "Ra before um", "Ra after um", "depth mean um",
                     "depth std um", "depth min um", "depth max um", "depth variation um", "entry dimple um"],
                    rows), "",
             _table(["", "Ra before um", "Ra after HFPC um", "Ra after CFPC um"],
                    [["paper (measured, Q235)", _f(PAPER_RA["before"], 3), _f(PAPER_RA[CAREFUL], 3),
                      _f(PAPER_RA[PROPOSED], 3)],
                     ["this model (mean over seeds)", _f(summary["ra_before"], 3), _f(summary["ra_hfpc"], 4),
                      _f(summary["ra_cfpc"], 4)]]), "",
             "The absolute Ra after the pass is set by the model's parameters (k_p x k_winkler x surface "
             "speed x time under the patch), which were chosen, not fitted; only the HFPC/CFPC comparison "
             "on the same plate is meaningful.", "", "![grinding](fig/grinding.png)", ""]
    return "\n".join(lines), summary


def _sec_stability(res: dict[str, CaseResult], plan: Plan, out: Path) -> tuple[str, dict[str, Any]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cfpc_mj.controllers.impedance import beta_max

    rows, pts = [], []
    onset: dict[float, float] = {}
    imp_first = None
    for k_e in plan.stab_k_e:
        for mult in plan.stab_mult:
            r = res.get(f"stab/k_e={k_e:g}/x{mult:g}")
            if r is None:
                continue
            beta = float(dict(r.case.params).get("beta", float("nan")))
            uns = _unstable(r)
            imp_first = imp_first or getattr(r, "ctrl_params", None)
            pts.append((k_e, beta, mult, uns))
            if uns and k_e not in onset:
                onset[k_e] = mult
            rows.append([f"{k_e:g}", f"{mult:g}", _f(beta, 4), "unstable" if uns else "stable",
                         _f(_feat(r, "osc_pp_last"), 2), _f(_m(r, "overshoot_pct"), 1),
                         _f(_m(r, "contact_losses"), 0), _status(r)])
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    if imp_first:
        ks = np.geomspace(min(plan.stab_k_e) / 2, max(plan.stab_k_e) * 2, 100)
        bound = [beta_max(imp_first["m"], imp_first["b"], imp_first["k"], k, 1 / 500.0) for k in ks]
        ax.plot(ks, bound, "k-", label="eq. 33 bound (500 Hz)")
    for uns in (False, True):
        sel = [(k, b) for k, b, _, u in pts if u == uns]
        if sel:
            ax.plot(*zip(*sel, strict=True), "rx" if uns else "go", ms=8,
                    label="unstable / oscillating (measured)" if uns else "stable (measured)")
    ax.set(xscale="log", yscale="log", xlabel="k_e (N/m)", ylabel="beta",
           title="Adaptive impedance: beta vs the eq. 33 bound")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save_figure(fig, out, "stability.png", dpi=120)
    onset_rows = [[f"{k:g}", f"{onset[k]:g}" if k in onset else f"> {max(plan.stab_mult):g}"]
                  for k in plan.stab_k_e]
    text = "\n".join([
        "## 4. Stability map of the adaptive impedance law", "",
        "beta swept as multiples of the eq. 33 bound alpha b (k + k_e) / (2 k_e (alpha b + m)) with the true "
        "k_e, the law's m, b, k (CFPC's) and alpha = 1/500 s, on the plane (constant 10 N, 2.5 s dwell). "
        "Binary selection so that the law acts alone after contact. A run is classed unstable if it stopped "
        f"(safety limit / non-finite), lost contact, or its true force varies more than {OSC_THRESHOLD:g} x f_d "
        "peak-to-peak over the last 1 s of the dwell.", "",
        _table(["k_e N/m", "beta / bound", "beta", "class", "pp last 1 s N", "overshoot %", "losses", "status"],
               rows), "",
        "Measured onset (smallest tested multiple of the bound classed unstable):", "",
        _table(["k_e N/m", "onset (x bound)"], onset_rows), "",
        "The bound ignores servo lag, the filter and the delay, and the stiffness the controller sees is the "
        "servo in series with k_e (lower than k_e), so it is necessary, not sufficient.", "",
        "![stability](fig/stability.png)", ""])
    return text, {"onset": onset, "pts": pts}


def _sec_ablation(res: dict[str, CaseResult], plan: Plan) -> str:
    rows = []
    for surf in plan.ablation_surfaces:
        for sel in ("binary", "weighted"):
            for law in ("impedance", "adaptive"):
                r = res.get(f"abl/{surf}/{sel}+{law}")
                rows.append([surf, sel, "fixed" if law == "impedance" else "adaptive",
                             _f(_m(r, "overshoot_pct"), 2), _f(_m(r, "settling_time"), 2),
                             _f(_m(r, "steady_state_error"), 3), _f(_m(r, "rmse_traverse"), 3),
                             _f(_feat(r, "s_jump"), 2), _status(r)])
    return "\n".join([
        "## 5. Ablation: selection x force law", "",
        "CFPC's parameters (m, b, k, f_lim, lam, frozen reference) with the selection policy and the force law "
        "swapped (controller.compose). Fixed impedance: beta = 0, reference from the nominal stiffness "
        "(3 x k_e). Constant 10 N profile, seed 0. s jump: largest per-tick change of the selection weight "
        "(1 = hard switch).", "",
        _table(["surface", "selection", "impedance", "overshoot % (true)", "settling s", "sse N",
                "RMSE traverse N", "s jump", "status"], rows), ""])


SENS_UNITS = {"f_lim": "N", "lam": "", "k_e": "N/m", "offset": "m", "noise": "N", "control_rate": "Hz",
              "approach_speed": "m/s"}


def _sec_sensitivity(res: dict[str, CaseResult], plan: Plan, out: Path) -> tuple[str, list[list[str]]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = list(plan.sens)
    ncol = 3
    nrow = max(1, math.ceil(len(params) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(11.0, 3.4 * nrow), squeeze=False)
    rows, envelope = [], []
    for ax, param in zip(axes.ravel(), params, strict=False):
        vals = plan.sens[param]
        for i, c in enumerate((PROPOSED, CAREFUL)):
            ys = [_m(res.get(f"sens/{param}={v:g}/{c}"), "overshoot_pct") for v in vals]
            if all(not math.isfinite(y) for y in ys) and not any(f"sens/{param}={v:g}/{c}" in res for v in vals):
                continue
            ax.plot(vals, [max(y, 0.0) if math.isfinite(y) else np.nan for y in ys], "o-", color=f"C{i}",
                    label=c.upper())
            bad = [v for v, y in zip(vals, ys, strict=True) if not math.isfinite(y)]
            if bad:  # no valid engagement window (false contact detection): mark at the top
                ax.plot(bad, [50.0] * len(bad), "x", color=f"C{i}", ms=9, label=f"{c.upper()} n/a (false contact)")
        ax.axhline(NO_OVERSHOOT_PCT, color="r", ls="--", lw=1, label="2%")
        ax.set(title=param, xlabel=f"{param} ({SENS_UNITS.get(param, '')})", ylabel="overshoot % (true)")
        if param in ("k_e", "lam"):
            ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ok_vals = []
        for v in vals:
            for c in (PROPOSED, CAREFUL):
                r = res.get(f"sens/{param}={v:g}/{c}")
                if r is None:
                    continue
                rows.append([param, f"{v:g}", c.upper(), _f(_m(r, "overshoot_pct"), 2),
                             _f(_m(r, "overshoot_measured_pct"), 2), _f(_m(r, "settling_time"), 2),
                             _f(_m(r, "peak_force_n"), 1), _status(r)])
            if _no_overshoot(res.get(f"sens/{param}={v:g}/{PROPOSED}")):
                ok_vals.append(v)
        fails = [v for v in vals if v not in ok_vals]
        envelope.append([param, ", ".join(f"{v:g}" for v in vals), ", ".join(f"{v:g}" for v in ok_vals) or "none",
                         ", ".join(f"{v:g}" for v in fails) or "none"])
    for ax in axes.ravel()[len(params):]:
        ax.axis("off")
    fig.tight_layout()
    _save_figure(fig, out, "sensitivity.png", dpi=110)
    for c in (PROPOSED, CAREFUL):
        r = res.get(f"sens/rate125_slow=0.0075/{c}")
        if r is not None:
            rows.append(["125 Hz + 7.5 mm/s approach", "125", c.upper(), _f(_m(r, "overshoot_pct"), 2),
                         _f(_m(r, "overshoot_measured_pct"), 2), _f(_m(r, "settling_time"), 2),
                         _f(_m(r, "peak_force_n"), 1), _status(r)])
    r = res.get(f"sens/rate125_slow=0.0075/{PROPOSED}")
    if r is not None:
        envelope.append(["125 Hz with 7.5 mm/s approach", "0.0075 m/s", "0.0075" if _no_overshoot(r) else "none",
                         "none" if _no_overshoot(r) else "0.0075"])
    text = "\n".join([
        "## 6. Sensitivity of CFPC: where does 'no overshoot' stop holding?", "",
        f"Plane, constant 10 N, one parameter changed at a time from the defaults (k_e 2e4 N/m, offset -4 mm, "
        f"noise 0.2 N, 500 Hz, approach 10 mm/s, f_lim 10 N, lam 1); seed 0, {plan.short:g} s runs (engagement "
        "only, lengthened where contact comes late). "
        f"'No overshoot' = true-force overshoot < {NO_OVERSHOOT_PCT:g}%, the run stable and contact detected "
        "no earlier than the true touch. HFPC shown beside CFPC for the environment parameters. n/a overshoot: "
        "the engagement window is empty because the detector latched before the tool touched (see status).", "",
        _table(["parameter", "value", "controller", "overshoot % (true)", "overshoot % (F/T)", "settling s",
                "peak N", "status"], rows), "",
        "### Operating envelope (CFPC, tested values)", "",
        _table(["parameter", "tested", "< 2% holds", "fails"], envelope), "",
        "![sensitivity](fig/sensitivity.png)", ""])
    return text, envelope


def _claims(res: dict[str, CaseResult], plan: Plan, grind: dict[str, float], stab: dict[str, Any]) -> str:
    rows = []

    def worst(c: str, prof: str, key: str = "overshoot_pct") -> float:
        vals = [_m(res.get(f"track/{s}/{prof}/{c}"), key) for s in plan.surfaces]
        vals = [v for v in vals if math.isfinite(v)]
        return max(vals) if vals else float("nan")

    def ok_all(c: str, prof: str) -> bool:
        return all(res.get(f"track/{s}/{prof}/{c}") is not None and res[f"track/{s}/{prof}/{c}"].status == "ok"
                   for s in plan.surfaces)

    w_c, w_h, w_n = worst(PROPOSED, "constant"), worst(CAREFUL, "constant"), worst(NAIVE, "constant")
    rows.append(["CFPC reaches the desired force without overshoot (constant 10 N, all surfaces)",
                 f"worst true-force overshoot {_f(w_c)}% (criterion < {NO_OVERSHOOT_PCT:g}%)",
                 "holds" if w_c < NO_OVERSHOOT_PCT and ok_all(PROPOSED, "constant") else "does not hold"])
    naive_peak = worst(NAIVE, "constant", "peak_force_n")
    rows.append(["HFPC overshoots at the switch from position to force control",
                 f"careful HFPC worst {_f(w_h)}%; naive HFPC worst {_f(w_n)}% (peak {_f(naive_peak, 1)} N)",
                 ("holds for the naive baseline only" if w_h < NO_OVERSHOOT_PCT <= w_n else
                  "holds" if w_h >= NO_OVERSHOOT_PCT else "does not hold")])
    both_small = w_c < NO_OVERSHOOT_PCT and w_h < NO_OVERSHOOT_PCT and abs(w_c - w_h) < 0.5
    rows.append(["CFPC overshoots less than HFPC", f"CFPC {_f(w_c)}% vs careful HFPC {_f(w_h)}% (worst case)",
                 "holds" if w_c < w_h and not both_small else
                 "no difference: both below 2%, within 0.5% of each other (0.05 N at 10 N)" if both_small
                 else "does not hold (at default tuning)"])
    jumps = {c: [_feat(res[k], "s_jump") for s in plan.surfaces
                 if (k := f"track/{s}/constant/{c}") in res] for c in (PROPOSED, CAREFUL)}
    jc, jh = _mean(jumps[PROPOSED]), _mean(jumps[CAREFUL])
    rows.append(["CFPC's weights change smoothly (HFPC switches 0/1)",
                 f"largest per-tick change of s: CFPC {_f(jc)}, HFPC {_f(jh)}",
                 "holds" if math.isfinite(jc) and jc < 0.5 <= jh else "does not hold"])
    rv_c = _mean([_m(res.get(f"track/{s}/variable/cfpc"), "rmse_traverse") for s in plan.surfaces])
    rv_h = _mean([_m(res.get(f"track/{s}/variable/hfpc"), "rmse_traverse") for s in plan.surfaces])
    rows.append(["CFPC tracks a variable force better than HFPC",
                 f"mean traverse RMSE over surfaces: CFPC {_f(rv_c, 3)} N, HFPC {_f(rv_h, 3)} N",
                 "holds" if rv_c < rv_h else "does not hold"])
    sse = [abs(_m(res.get(f"track/{s}/constant/cfpc"), "steady_state_error")) for s in plan.surfaces]
    rows.append(["Zero steady-state force error for a step (adaptive impedance)",
                 f"CFPC worst abs(mean error) over the last 0.3 s of the dwell: "
                 f"{_f(max(sse) if sse else float('nan'), 3)} N",
                 "holds" if sse and max(sse) < 0.1 else "does not hold"])
    ra_h, ra_c = grind.get("ra_hfpc", float("nan")), grind.get("ra_cfpc", float("nan"))
    rows.append(["Grinding at 10 N: Ra 0.49 -> 0.059 um (HFPC), 0.031 um (CFPC); CFPC about half of HFPC",
                 f"model: {_f(grind.get('ra_before', float('nan')), 3)} -> {_f(ra_h, 4)} um (HFPC), "
                 f"{_f(ra_c, 4)} um (CFPC); ratio {_f(ra_c / ra_h if ra_h else float('nan'), 3)}",
                 "holds" if ra_c < 0.8 * ra_h else
                 "does not hold: no difference (the careful HFPC does not overshoot either)"
                 if abs(ra_c - ra_h) <= 0.05 * ra_h else
                 "CFPC lower, but not by much" if ra_c < ra_h else "does not hold"])
    onset = stab.get("onset", {})
    stable_above = [m for _, _, m, u in stab.get("pts", []) if not u and m > 1.0]
    unstable_below = sorted({m for _, _, m, u in stab.get("pts", []) if u and m < 1.0})
    rows.append(["Adaptive impedance is stable for 0 < beta < eq. 33 bound",
                 (f"unstable below the bound at multiples {', '.join(f'{m:g}' for m in unstable_below)}; "
                  if unstable_below else "no unstable run below the bound; ")
                 + (f"stable above it at {', '.join(f'{m:g}' for m in sorted(set(stable_above)))}"
                    if stable_above else "no stable run above it")
                 + f" (onset by k_e: {', '.join(f'{k:g}: x{v:g}' for k, v in onset.items()) or 'none seen'})",
                 "bound is not sufficient" if unstable_below else "holds on the tested grid"])
    return "\n".join(["## 7. The paper's claims against our numbers", "",
                      _table(["paper's claim", "our number", "verdict"], rows), ""])


def _sec_front(res: dict[str, CaseResult], plan: Plan, out: Path) -> tuple[str, dict[float, dict[str, float]]]:
    """Overshoot against settling time, each preset's adaptation rate scaled: the comparison that is
    honest when both controllers can be tuned under 2% (a front, not a point)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, best = [], {}
    fig, axes = plt.subplots(1, len(plan.front_k_e), figsize=(4.2 * len(plan.front_k_e), 3.8), squeeze=False)
    for ax, k_e in zip(axes[0], plan.front_k_e, strict=True):
        best[k_e] = {}
        for c, marker in ((CAREFUL, "s"), (PROPOSED, "o")):
            pts = []
            for scale in plan.front_scale:
                r = res.get(f"front/k_e={k_e:g}/{c}/x{scale:g}")
                os_, ts = _m(r, "overshoot_pct"), _m(r, "settling_time")
                rows.append([f"{k_e:g}", _label(c), f"x{scale:g}", _f(os_, 2), _f(ts, 2), _status(r)])
                if np.isfinite(os_) and np.isfinite(ts):
                    pts.append((ts, os_))
            ok = [ts for ts, os_ in pts if os_ < NO_OVERSHOOT_PCT]
            best[k_e][c] = min(ok) if ok else float("nan")
            if pts:  # joined in order of increasing beta: the tuning path
                xs, ys = zip(*pts, strict=True)
                ax.plot(xs, ys, marker=marker, label=_label(c).split(" (")[0] + " (beta x0.5 ... x8)")
        ax.axhline(NO_OVERSHOOT_PCT, color="grey", lw=0.8, ls="--")
        ax.set_yscale("symlog", linthresh=2.0)  # linear below the 2% line, logarithmic above
        ax.set_ylim(bottom=0.0)
        ax.set_title(f"k_e = {k_e:g} N/m")
        ax.set_xlabel("settling time (s)")
        ax.set_ylabel("overshoot, true force (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save_figure(fig, out, "front.png", dpi=100)
    summary = [[f"{k:g}", _f(v.get(CAREFUL), 2), _f(v.get(PROPOSED), 2)] for k, v in best.items()]
    text = "\n".join([
        "## 8. Overshoot against settling time (each preset's adaptation rate scaled)", "",
        "With a bumpless switch both controllers can be tuned under 2%, so one tuning point says little: "
        "here each preset keeps its own law (m, b, k) and selection and its beta is scaled, on the plane at "
        "three stiffnesses (constant 10 N, 3 s dwell, seed 0). The fastest settling reachable under 2% "
        "overshoot is the figure of merit (on this grid of beta, a factor 2 apart).", "",
        _table(["k_e N/m", "fastest settling under 2%, HFPC (s)", "fastest settling under 2%, CFPC (s)"], summary), "",
        _table(["k_e N/m", "controller", "beta scale", "overshoot % (true)", "settling s", "status"], rows), "",
        "![front](fig/front.png)", ""])
    return text, best


# -- candidate against the baselines -----------------------------------------------------------------
VS_COLS = (("overshoot_pct", "overshoot % (true)", 2), ("peak_force_n", "peak N", 1),
           ("settling_time", "settling s", 2), ("rmse", "RMSE N", 3), ("rmse_traverse", "RMSE traverse N", 3),
           ("contact_losses", "losses", 0))
#: Run statuses whose metrics stand (bench.summarize's rule: a degraded run completed).
MEASURED = ("ok", "degraded")
#: The metrics drawn in the candidate figure (lower is better for each) and their units.
VS_PLOT = (("overshoot_pct", "overshoot, true force (%)"), ("peak_force_n", "peak force (N)"),
           ("settling_time", "settling time (s)"), ("rmse", "force RMSE (N)"))


def _sec_candidate(res: dict[str, CaseResult], plan: Plan, out: Path, spec: str, number: int) -> str:
    """Section `number`: controller `spec` against bench's default controllers (the baselines) on
    candidate_surfaces(plan), constant profile, seed 0: a table per surface, how often the candidate is
    at least as good as the best baseline, and a grouped-bar figure fig/candidate-<spec>.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_id = {r.case.run_id: r for r in res.values() if isinstance(r.case, ReportCase)}
    ctrls = list(dict.fromkeys((spec, *DEFAULT_CONTROLLERS)))
    baselines = [c for c in ctrls if c != spec]
    surfaces = candidate_surfaces(plan)

    def get(surf: str, c: str) -> CaseResult | None:
        return by_id.get(_vs_case(plan, surf, c).run_id)

    rows = []
    for surf in surfaces:
        for c in ctrls:
            r = get(surf, c)
            rows.append([surf, f"**{c}** (candidate)" if c == spec else c]
                        + [_cell(_m(r, k), d) for k, _, d in VS_COLS] + [_status(r)])
    wins = []
    for key, head, _ in VS_COLS:
        n_ok = n = 0
        for surf in surfaces:
            rc = get(surf, spec)
            cand = _m(rc, key) if rc is not None and rc.status in MEASURED else float("nan")
            base = [_m(rb, key) for c in baselines if (rb := get(surf, c)) is not None and rb.status in MEASURED]
            base = [abs(v) for v in base if math.isfinite(v)]
            if not base:
                continue
            n += 1
            n_ok += math.isfinite(cand) and abs(cand) <= min(base)
        wins.append([head, f"{n_ok} / {n}"])
    n_status = sum(1 for surf in surfaces if (r := get(surf, spec)) is not None and r.status == "ok")
    width = max(6.0, 1.1 * len(surfaces) + 2.5) + 3.0  # in: the bars, and the legend beside them
    fig, axes = plt.subplots(len(VS_PLOT), 1, figsize=(width, 2.6 * len(VS_PLOT)), squeeze=False)
    x = np.arange(len(surfaces))
    w = 0.8 / len(ctrls)
    for ax, (key, ylabel) in zip(axes[:, 0], VS_PLOT, strict=True):
        for j, c in enumerate(ctrls):
            ys = [_m(get(s, c), key) for s in surfaces]
            ax.bar(x + (j - (len(ctrls) - 1) / 2) * w, [y if math.isfinite(y) else 0.0 for y in ys], w,
                   label=f"{c} (candidate)" if c == spec else c, color=f"C{j}",
                   hatch="//" if c == spec else None, edgecolor="k" if c == spec else None)
            for xi, y in zip(x, ys, strict=True):
                if not math.isfinite(y):  # undefined (never settled, no contact, failed): marked, not drawn
                    ax.text(xi + (j - (len(ctrls) - 1) / 2) * w, 0.0, "n/a", rotation=90, ha="center",
                            va="bottom", fontsize=6)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.set_xticks(x, surfaces, rotation=20, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: never over a bar
    axes[0, 0].set_title(f"{spec} against the baselines (constant 10 N, seed 0)", fontsize=9)
    fig.tight_layout()
    name = f"candidate-{file_slug(spec)}.png"
    _save_figure(fig, out, name, dpi=110)
    dur = "the scenario's duration" if plan.duration is None else f"{plan.duration:g} s runs"
    return "\n".join([
        f"## {number}. Candidate against the baselines: `{spec}`", "",
        f"The candidate `{spec}` (default parameters) beside the baselines ({', '.join(baselines)}) on "
        f"{', '.join(surfaces)}: each surface in the paper's idealised world and in a real UR5e's world "
        f"(`-ur5e`: servoJ latency, the built-in sensor). Constant 10 N profile, seed 0, {dur}; the same "
        "metrics as the rest of the report (overshoot on the true force in the engagement window, peak "
        "true force, settling time, force RMSE over the run and over the traverse, contact losses). One "
        f"seed: for spreads run `cfpc-bench bench --controllers {spec}`. The candidate ran ok on "
        f"{n_status} of {len(surfaces)} surfaces.", "",
        _table(["surface", "controller"] + [h for _, h, _ in VS_COLS] + ["status"], rows), "",
        "Surfaces where the candidate is at least as good as the best baseline (absolute values, lower is "
        "better; over the runs that completed, ok or degraded, as bench's summary counts them; a candidate "
        "run that went unstable or failed, or whose value is undefined, counts as not):", "",
        _table(["metric", "candidate <= best baseline"], wins), "",
        f"![candidate {spec}](fig/{name})", ""])


def _saved_trace(res: dict[str, CaseResult], run_id: tuple):
    """The saved trace of the run with this run_id (any section's), or None."""
    from cfpc_mj.loop.trace import Trace

    for r in res.values():
        c = r.case
        if isinstance(c, ReportCase) and c.run_id == run_id and c.save and c.runs_dir:
            path = Path(c.runs_dir) / c.name / "trace.npz"
            if path.exists():
                return Trace.load(path)
    return None


def _sec_force_mode(res: dict[str, CaseResult], plan: Plan, out: Path, number: int) -> str:
    """Section `number`: the proposed CFPC and the real-world CFPC against UR's own force_mode presets
    (FORCE_MODE_SECTION) on candidate_surfaces(plan), constant profile, seed 0: a table, a count of the
    surfaces where a CFPC is at least as good as the best force-mode preset, and fig/force-mode.png (the
    true contact force of each controller over time, one panel per surface)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_id = {r.case.run_id: r for r in res.values() if isinstance(r.case, ReportCase)}
    surfaces = candidate_surfaces(plan)
    cfpcs = [c for c in FORCE_MODE_SECTION if c not in with_role("force-mode")]
    modes = [c for c in FORCE_MODE_SECTION if c in with_role("force-mode")]

    def get(surf: str, c: str) -> CaseResult | None:
        return by_id.get(_vs_case(plan, surf, c).run_id)

    rows = [[surf, c] + [_cell(_m(r, k), d) for k, _, d in VS_COLS] + [_status(r)]
            for surf in surfaces for c in FORCE_MODE_SECTION for r in [get(surf, c)]]
    ok = {c: sum(1 for s in surfaces if (r := get(s, c)) is not None and r.status == "ok") for c in FORCE_MODE_SECTION}
    wins = []
    for c in cfpcs:
        for key, head, _ in VS_COLS[:3]:
            n_ok = n = 0
            for surf in surfaces:
                base = [abs(_m(rb, key)) for m in modes if (rb := get(surf, m)) is not None and rb.status in MEASURED
                        and math.isfinite(_m(rb, key))]
                rc = get(surf, c)
                if not base:  # no force-mode preset completed here: CFPC wins if it completed at all
                    n += 1
                    n_ok += rc is not None and rc.status == "ok"
                    continue
                cand = _m(rc, key) if rc is not None and rc.status in MEASURED else float("nan")
                n += 1
                n_ok += math.isfinite(cand) and abs(cand) <= min(base)
            wins.append([c, head, f"{n_ok} / {n}"])
    cols = 2
    nrow = max(1, math.ceil(len(surfaces) / cols))
    fig, axes = plt.subplots(nrow, cols, figsize=(11.0, 2.4 * nrow), squeeze=False, sharey=True)
    for ax, surf in zip(axes.flat, surfaces, strict=False):
        for j, c in enumerate(FORCE_MODE_SECTION):
            tr = _saved_trace(res, _vs_case(plan, surf, c).run_id)
            if tr is None or tr.n < 2:
                continue
            dt = float(np.median(np.diff(tr["t"])))
            ax.plot(tr["t"], _smooth(np.nan_to_num(tr["f_true"]), max(1, int(round(0.02 / dt)))), lw=0.9,
                    color=f"C{j}", label=c, ls="-" if c in cfpcs else "--")
            if j == 0:
                ax.plot(tr["t"], tr["f_des"], color="k", lw=0.6, ls=":", label="desired")
        ax.set_title(surf, fontsize=9)
        ax.set_ylim(-2.0, 40.0)
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (s)", fontsize=8)
    for ax in axes.flat[len(surfaces):]:
        ax.set_visible(False)
    axes[0, 0].set_ylabel("true contact force, 20 ms mean (N)", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    _save_figure(fig, out, "force-mode.png", dpi=110)
    dur = "the scenario's duration" if plan.duration is None else f"{plan.duration:g} s runs"
    return "\n".join([
        f"## {number}. CFPC against UR's force_mode", "",
        f"What a UR integrator already has, UR's own force_mode ({', '.join(modes)}; run on the simulated control "
        "box as the robot runs it, docs/ur-force-mode.md), beside the paper's CFPC and the project's CFPC for a "
        f"real UR's world ({', '.join(cfpcs)}) on {', '.join(surfaces)}: each surface in the paper's idealised "
        f"world and in a real UR5e's world. Constant 10 N profile, seed 0, {dur}; the same metrics and status "
        "rules as every controller (an impact over 1.5 x f_d is degraded). Runs ok: "
        + ", ".join(f"{c} {ok[c]} of {len(surfaces)}" for c in FORCE_MODE_SECTION) + ".", "",
        _table(["surface", "controller"] + [h for _, h, _ in VS_COLS] + ["status"], rows), "",
        "Surfaces where each CFPC is at least as good as the best force-mode preset (absolute values, lower is "
        "better; over the runs that completed; where no force-mode preset completed, a CFPC run that is ok "
        "counts as better):", "",
        _table(["controller", "metric", "<= best force mode"], wins), "",
        "The figure: each run's true contact force (20 ms mean) over time, one panel per surface; the axis stops at "
        "40 N (the peaks are in the table).", "",
        "![CFPC against UR's force_mode](fig/force-mode.png)", ""])


# -- entry points ------------------------------------------------------------------------------------
def check_candidates(candidates: Sequence[str]) -> None:
    """Resolve and build each candidate controller spec before anything runs; raises
    api.ControllerError with a line for the user (a missing file, attribute, or no step())."""
    from cfpc_mj.controllers.registry import resolve

    for spec in candidates:
        resolve(spec).build()


def make_report(out_dir: str | Path, jobs: int = 2, quick: bool = False, plan: Plan | None = None,
                progress: Callable[[int, int, CaseResult], None] | None = None,
                candidates: Sequence[str] = (), resume: bool = False) -> Path:
    """Run every case of the plan (default: the full plan, or Plan.quick() when quick) and write
    out_dir/report.md, out_dir/fig/*.png and the traces used by the figures (out_dir/runs). candidates:
    controller specs (registry) each given a 'candidate against the baselines' section (checked
    first: ControllerError for a bad spec). Every finished run is kept in out_dir/results.pkl as it
    comes; resume: run only the cases not in it (those of an interrupted report with the same plan),
    else a previous one is set aside as results.<time>.pkl. Returns the path of report.md."""
    out = Path(out_dir)
    candidates = tuple(dict.fromkeys(candidates))
    check_candidates(candidates)
    out.mkdir(parents=True, exist_ok=True)
    plan = plan or (Plan.quick() if quick else Plan())
    t0 = time.perf_counter()
    case_list = plan_cases(plan, candidates, runs_dir=out / "runs")
    store = ResultStore(out, "pickle")  # results.pkl: the report's results hold arrays (grinding profiles)
    res: dict[str, CaseResult] = read_cache(store, case_list) if resume else {}
    # resume: rewritten with what is kept (a record cut by a kill is gone); else the old file set aside
    store.open(resume, keep=list(res.values()))
    n_resumed = len(res)
    try:
        run_cases(case_list, jobs=jobs, progress=progress, done=res, store=store)
    except KeyboardInterrupt:  # what finished is listed (its traces are in runs/); no report from part of it
        atomic_write_json(out / "interrupted.json", {
            "interrupted": True, "n_cases": len(case_list), "n_done": len(res), "n_resumed": n_resumed,
            "wall_time_s": round(time.perf_counter() - t0, 1),
            "done": {k: {"status": r.status, "reason": r.reason} for k, r in sorted(res.items())}}, indent=1)
        raise
    (out / "interrupted.json").unlink(missing_ok=True)
    wall = time.perf_counter() - t0
    s1 = _sec_simulations(res, plan, out)
    s2 = _sec_tracking(res, plan)
    s3, grind = _sec_grinding(res, plan, out)
    s4, stab = _sec_stability(res, plan, out)
    s5 = _sec_ablation(res, plan)
    s6, _ = _sec_sensitivity(res, plan, out)
    s7 = _claims(res, plan, grind, stab)
    s8, _ = _sec_front(res, plan, out)
    s9 = _sec_force_mode(res, plan, out, 9)
    s10 = [_sec_candidate(res, plan, out, spec, 10 + i) for i, spec in enumerate(candidates)]
    n_bad = sum(r.status == "failed" for r in res.values())
    head = "\n".join([
        "# CFPC vs HFPC: reproduction of the paper's evaluation", "",
        f"Generated by `cfpc-bench report` ({'quick' if quick else 'full'} plan): {len(case_list)} simulated runs "
        f"on {jobs} worker(s) in {wall:.0f} s wall"
        + (f" ({n_resumed} of them kept from the previous run, --resume)" if n_resumed else "")
        + f"; {n_bad} failed to run. Simulation (MuJoCo UR5e cell), not "
        "hardware; grinding numbers come from a removal model. Forces N, lengths m unless stated, overshoot "
        "on the true contact force.", "",
        "Contents: 1 simulations (Figs. 4-6 style), 2 tracking tables, 3 grinding, 4 stability map, "
        "5 ablation, 6 sensitivity and operating envelope, 7 claims table, 8 overshoot-settling front, "
        "9 CFPC against UR's force_mode"
        + (f", 10-{9 + len(candidates)} candidate(s) against the baselines" if len(candidates) > 1 else
           ", 10 candidate against the baselines" if candidates else "") + ".", ""])
    failed = [f"- `{k}`: {r.reason}" for k, r in sorted(res.items()) if r.status == "failed"]
    tail = ["## Runs that failed to run", "", *failed, ""] if failed else []
    report = out / "report.md"
    atomic_write_text(report, "\n".join([head, s7, s1, s2, s3, s4, s5, s6, s8, s9, *s10, *tail]))
    return report
