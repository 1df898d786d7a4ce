"""The built-in controllers in one table: name, class, parameters, a description made from the
parameters, a short label for tables and plots, and the roles by which the commands pick them.

Every command reads this table and nothing else: the registry (`cfpc-bench controllers`, specs), bench's
default matrix (role `bench`), the robustness grid's default controllers (role `robustness`) and the
report's paper presets (roles `paper-careful`, `paper-proposed`, `paper-naive`) and its force-mode section
(roles `force-mode`, `real-world`). No command names a
controller in its code; a description states numbers only through the parameters it is made from, so it
cannot drift from them (the old hand-written "20 ms debounce" of cfpc-robust was 4 ms in its parameters).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: The roles a preset can have (see the module doc): `force-mode` the presets of UR's own force_mode and
#: `real-world` the project's CFPC for a real UR's world, which the report's section "CFPC against UR's
#: force_mode" sets beside the paper's proposed controller.
#: `field` the field's force-tracking laws (controllers/field.py); `learned` a trained policy
#: (controllers/learned.py); `leaderboard` the leaderboard's built-ins.
ROLES = ("bench", "robustness", "paper-careful", "paper-proposed", "paper-naive", "force-mode", "real-world",
         "field", "learned", "leaderboard")


@dataclass(frozen=True)
class Preset:
    """One built-in controller. factory: its class (built as factory(params)); params: its parameter
    dataclass instance; describe: the one-line description from the parameters; label: its name in
    tables and plots; roles: of ROLES; tuned_on: every scenario its parameters were chosen or tuned on
    (the leaderboard refuses a controller tuned on its test split); tuning: how they were chosen."""

    name: str
    factory: Callable[..., Any]
    params: Any
    describe: Callable[[Any], str]
    label: str
    roles: tuple[str, ...] = ()
    tuned_on: tuple[str, ...] = ()
    tuning: str = ""

    @property
    def description(self) -> str:
        return self.describe(self.params)


def _ms(x: float | None) -> str:
    return "n/a" if x is None else f"{x * 1e3:g} ms"


def _describe_cfpc(p) -> str:
    return (f"CFPC: weighted selection (weight regulator: pure force control at f_lim {p.f_lim:g} N, lambda "
            f"{p.lam:g}) + adaptive impedance (beta {p.beta:g}), position reference held at contact")


def _describe_hfpc(p) -> str:
    return (f"HFPC, careful: binary selection, contact after {p.debounce} ticks over the threshold, "
            f"{'bumpless transfer' if p.bumpless else 'no bumpless transfer'} (beta {p.beta:g})")


def _describe_hfpc_naive(p) -> str:
    return (f"HFPC, naive baseline: binary selection, the force law runs from the start around the nominal "
            f"surface (bumpless {p.bumpless}, beta {p.beta:g})")


def _describe_cfpc_robust(p) -> str:
    return (f"CFPC for a real UR5e's world: {_ms(p.debounce_s)} debounce, s latched at 0 once f >= f_lim "
            f"({p.f_lim:g} N), anti-windup, release after {_ms(p.release_s)} without force and re-approach, "
            f"guarded approach from {p.approach_guard * 1e3:g} mm, force-controlled feed (slows from "
            f"{p.feed_f_start:g} N over f_d), slope learnt over {p.slope_window * 1e3:g} mm and fed forward at "
            f"{p.slope_gain:g}")


def _table() -> dict[str, Preset]:
    from cfpc_mj.controllers import force_position as fp
    from cfpc_mj.controllers import ur_force_mode as fm

    C = fp.ForcePositionController
    paper = "the paper's impedance (m, b, k) with beta checked against eq. 33 on the idealised plane"
    rows = [
        Preset("hfpc", C, fp.HFPC, _describe_hfpc, "HFPC (careful: bumpless, debounced)",
               ("bench", "robustness", "paper-careful", "leaderboard"), ("plane",), paper),
        Preset("cfpc", C, fp.CFPC, _describe_cfpc, "CFPC", ("bench", "robustness", "paper-proposed", "leaderboard"),
               ("plane",), paper),
        # made for a real UR5e's world by measuring on its scenarios (force_position.py's CFPC_ROBUST note)
        Preset("cfpc-robust", C, fp.CFPC_ROBUST, _describe_cfpc_robust, "cfpc-robust",
               ("bench", "real-world", "leaderboard"), ("plane", "plane-ur5e", "slope-ur5e", "stepped-ur5e"),
               "debounce, guard, feed and slope settings measured on the UR5e-world plane, slope and step "
               "(and the noise x lag grid)"),
        Preset("hfpc-naive", C, fp.HFPC_NAIVE, _describe_hfpc_naive, "HFPC-naive (baseline: force law from t = 0)",
               ("paper-naive",), ("plane",), paper),
        Preset("ur-force-mode", fm.URForceMode, fm.PRESETS["ur-force-mode"], fm.describe, "ur-force-mode",
               ("bench", "force-mode", "leaderboard"), (), "not tuned: ur_rtde's start-up settings, as shipped"),
        Preset("ur-force-mode-tuned", fm.URForceMode, fm.PRESETS["ur-force-mode-tuned"], fm.describe,
               "ur-force-mode-tuned", ("bench", "force-mode", "leaderboard"), ("plane",),
               "grid of 36 settings on the idealised plane, seeds 0-2 (benchmarks/tune_ur_force_mode.py)"),
    ]
    from cfpc_mj.controllers import field as fc

    rows += [Preset(name, cls, params, describe, name, ("field", "leaderboard"), ("plane",),
                    "grid on the idealised plane, seed 0 (docs/field-controllers.md)")
             for name, (cls, params, describe) in fc.FIELD_PRESETS.items()]
    from cfpc_mj.controllers import learned as lc

    rows += [Preset(name, cls, params, describe, name, ("learned", "leaderboard"), ("plane",),
                    "PPO residual over cfpc on the idealised plane, seeds 100-203 "
                    "(benchmarks/train_residual_policy.py; its record: controllers/policies/residual_ppo.json)")
             for name, (cls, params, describe) in lc.LEARNED_PRESETS.items()]
    return {p.name: p for p in rows}


_PRESETS: dict[str, Preset] = {}


def presets() -> dict[str, Preset]:
    """Every built-in preset by name, in the table's order."""
    if not _PRESETS:
        _PRESETS.update(_table())
    return _PRESETS


def with_role(role: str) -> tuple[str, ...]:
    """The names of the presets with `role`, in the table's order."""
    if role not in ROLES:
        raise ValueError(f"unknown preset role {role!r}; allowed: {', '.join(ROLES)}")
    return tuple(name for name, p in presets().items() if role in p.roles)


def the_one(role: str) -> str:
    """The name of the one preset with `role` (ValueError unless exactly one has it)."""
    names = with_role(role)
    if len(names) != 1:
        raise ValueError(f"preset role {role!r} is held by {len(names)} presets ({', '.join(names)}), not one")
    return names[0]


def label(spec: str) -> str:
    """A controller's name in tables and plots: a preset's label, else the spec's name (after ':')."""
    p = presets().get(spec)
    if p is not None:
        return p.label
    return spec.rpartition(":")[2] if ":" in spec else spec


__all__ = ["ROLES", "Preset", "label", "presets", "the_one", "with_role"]
