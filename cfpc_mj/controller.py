"""Force/position controllers composed of a selection policy and a force law.

Along the force axis (the tool's z, the nominal surface normal) the command height is the blend
    h_cmd = s * h_pos + (1 - s) * h_force
of the position law (the path's reference height) and the force law (impedance.py). s comes from
the selection policy: `binary` (HFPC: 1 until contact is detected, then 0, latched) or `weighted`
(CFPC: s = weight_regulator(f, f_lim, lam)). Tangential axes and orientation are position-controlled.

Heights are along the nominal outward normal (m); forces are compressive (N, > 0 pressing).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Literal

import numpy as np

from .impedance import ImpedanceLaw, ImpedanceParams
from .regulator import weight_regulator

Selection = Literal["binary", "weighted"]
ForceLaw = Literal["impedance", "adaptive"]
PRESETS = ("hfpc", "cfpc", "hfpc-naive")


@dataclass(frozen=True)
class ControllerParams:
    """Every knob of a controller.

    selection: 'binary' (HFPC) or 'weighted' (CFPC). force_law: 'impedance' (fixed) or 'adaptive'.
    impedance: force-law parameters. f_lim (N), lam (1): weight regulator. f_on (N), debounce
    (ticks): contact detector on the filtered force. bumpless: the force law starts at contact, at
    the command height then, with Q = 0 (False: it runs from t = 0 around the nominal surface, the
    naive baseline). hold_reference: the position law's height freezes at contact (CFPC-hold)."""

    name: str = "cfpc"
    selection: Selection = "weighted"
    force_law: ForceLaw = "adaptive"
    impedance: ImpedanceParams = ImpedanceParams()
    f_lim: float = 10.0
    lam: float = 1.0
    f_on: float = 1.0
    debounce: int = 2
    bumpless: bool = True
    hold_reference: bool = True

    def to_dict(self) -> dict:
        return asdict(self)


def preset(name: str, control_rate: float = 500.0, k_e_nominal: float = 6.0e4) -> ControllerParams:
    """Named controller. beta is scaled by 500 / control_rate so that the adaptation's continuous
    rate (beta / alpha) is the same at 125 Hz as at 500 Hz."""
    scale = 500.0 / control_rate
    if name == "cfpc":
        imp = ImpedanceParams(m=0.5, b=2400.0, k=5.0e4, beta=0.02 * scale, k_e_nominal=k_e_nominal)
        return ControllerParams(name="cfpc", selection="weighted", force_law="adaptive", impedance=imp,
                                f_lim=10.0, lam=1.0, hold_reference=True)
    if name in ("hfpc", "hfpc-naive"):
        imp = ImpedanceParams(m=0.5, b=2400.0, k=2.0e4, beta=0.01 * scale, k_e_nominal=k_e_nominal)
        return ControllerParams(name=name, selection="binary", force_law="adaptive", impedance=imp,
                                bumpless=(name == "hfpc"), hold_reference=False)
    raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(PRESETS)}")


def compose(base: ControllerParams, selection: Selection | None = None,
            force_law: ForceLaw | None = None, **overrides: float) -> ControllerParams:
    """A preset with its selection policy, force law or scalar parameters replaced (ablations)."""
    imp_fields = {"m", "b", "k", "beta", "k_e_nominal"}
    imp = replace(base.impedance, **{k: v for k, v in overrides.items() if k in imp_fields})
    top = {k: v for k, v in overrides.items() if k not in imp_fields}
    p = replace(base, impedance=imp, **top)
    if selection or force_law:
        sel, law = selection or p.selection, force_law or p.force_law
        p = replace(p, selection=sel, force_law=law,
                    name=f"{'weighted' if sel == 'weighted' else 'binary'}+{law}")
    if p.force_law == "impedance":
        p = replace(p, impedance=replace(p.impedance, beta=0.0))
    return p


@dataclass
class ControlOutput:
    """One tick's decision. h_cmd, h_pos, h_force: heights (m); s: weight on the force axis;
    s_bin: HFPC's binary selection (1/0); q_b, q_k: adaptive terms; contact: detector state."""

    h_cmd: float
    h_pos: float
    h_force: float
    s: float
    s_bin: float
    q_b: float
    q_k: float
    contact: bool


class ForcePositionController:
    """HFPC or CFPC along one force axis; a plain object: all state is in its attributes."""

    def __init__(self, params: ControllerParams, dt: float) -> None:
        if params.selection not in ("binary", "weighted"):
            raise ValueError(f"selection must be 'binary' or 'weighted', got {params.selection!r}")
        if params.force_law not in ("impedance", "adaptive"):
            raise ValueError(f"force_law must be 'impedance' or 'adaptive', got {params.force_law!r}")
        self.p = params
        self.dt = dt
        self.law = ImpedanceLaw(params.impedance, dt, adaptive=params.force_law == "adaptive")
        self.reset(0.0)

    def reset(self, h0: float) -> None:
        """Start in free space with the command at height h0 (m)."""
        self.h_cmd = h0
        self.contact = False
        self._above = 0
        self.h_hold = np.nan
        self.active = not self.p.bumpless
        self.law.reset(0.0)  # naive baseline: around the nominal surface, from t = 0

    def _detect(self, f: float) -> bool:
        """Debounced, latched contact detection on the filtered force."""
        if not self.contact:
            self._above = self._above + 1 if f > self.p.f_on else 0
            if self._above >= self.p.debounce:
                self.contact = True
                return True
        return False

    def step(self, f: float, f_d: float, h_ref: float) -> ControlOutput:
        """One tick. f: filtered compressive force (N); f_d: desired (N); h_ref: path height (m)."""
        just_touched = self._detect(f)
        if just_touched:
            self.h_hold = self.h_cmd
            if self.p.bumpless:
                self.law.reset(self.h_cmd)
                self.active = True
        h_pos = self.h_hold if (self.p.hold_reference and self.contact) else h_ref
        h_force = self.law.step(f, f_d) if self.active else self.h_cmd
        s_bin = 0.0 if self.contact else 1.0
        if self.p.selection == "binary":
            s = s_bin
        else:
            s = float(weight_regulator(f, self.p.f_lim, self.p.lam)) if self.contact else 1.0
        self.h_cmd = s * h_pos + (1.0 - s) * h_force
        return ControlOutput(self.h_cmd, h_pos, h_force, s, s_bin, self.law.q_b, self.law.q_k,
                             self.contact)
