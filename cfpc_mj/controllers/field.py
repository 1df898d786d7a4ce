"""Five force controllers from the field, built on the public API only (issue 22): direct PI force
control, parallel force/position control, impedance with reference adaptation, adaptive impedance and
admittance with online stiffness estimation. The laws, their sources and how the defaults were
chosen: docs/field-controllers.md.

Modules: field_base.py (the shared guarded approach, contact detection, the RLS spring estimator),
field_explicit.py (force-pi, parallel), field_impedance.py (impedance-ref, adaptive-impedance,
admittance-est). `FIELD_PRESETS`: name -> (class, default params, the function that describes them), read by
the preset table (controllers/presets.py).
"""

from __future__ import annotations

from cfpc_mj.controllers.field_base import RLS, GuardedApproach, SpringEstimator
from cfpc_mj.controllers.field_explicit import ForcePI, ForcePIParams, ParallelForcePosition, ParallelParams
from cfpc_mj.controllers.field_impedance import (
    AdaptiveImpedance,
    AdaptiveImpedanceParams,
    AdmittanceEst,
    AdmittanceEstParams,
    ImpedanceRef,
    ImpedanceRefParams,
)

__all__ = ["RLS", "GuardedApproach", "SpringEstimator", "ForcePI", "ForcePIParams", "ParallelForcePosition",
           "ParallelParams", "ImpedanceRef", "ImpedanceRefParams", "AdaptiveImpedance", "AdaptiveImpedanceParams",
           "AdmittanceEst", "AdmittanceEstParams", "FIELD_PRESETS"]


def _approach(p) -> str:
    return f"guarded approach {p.approach_speed * 1e3:g} mm/s from {p.guard_height * 1e3:g} mm"


def describe_force_pi(p: ForcePIParams) -> str:
    band = "always" if p.i_band is None else f"within {p.i_band:g} N"
    return (f"direct PI force control (Whitney; Volpe-Khosla): K_P {p.kp:g} m/s/N, K_I {p.ki:g} m/s^2/N "
            f"integrating {band}, {_approach(p)}")


def describe_parallel(p: ParallelParams) -> str:
    return (f"parallel force/position (Chiaverini-Sciavicco), world 3-vector: K_F {p.kf:g} m/N, K_I {p.ki:g} "
            f"m/s/N, {_approach(p)}")


def describe_impedance_ref(p: ImpedanceRefParams) -> str:
    return (f"impedance m {p.m:g} kg, b {p.b:g} N s/m, k {p.k:g} N/m with its reference from RLS estimates of "
            f"k_e, x_e (Seraji-Colbaugh), forgetting {p.lam:g}, {_approach(p)}")


def describe_adaptive_impedance(p: AdaptiveImpedanceParams) -> str:
    return (f"adaptive impedance, k = 0 (Jung-Hsia-Bonitz): m {p.m:g} kg, b {p.b:g} N s/m, eta {p.eta:g} at "
            f"500 Hz, {_approach(p)}")


def describe_admittance_est(p: AdmittanceEstParams) -> str:
    return (f"admittance with RLS stiffness estimate, gains for omega {p.omega:g} rad/s, zeta {p.zeta:g} (after "
            f"Roveda et al.), forgetting {p.lam:g}, {_approach(p)}")


#: name -> (class, default params, the description from the params); controllers/presets.py puts them in
#: the one preset table.
FIELD_PRESETS: dict[str, tuple[type, object, object]] = {
    "force-pi": (ForcePI, ForcePIParams(), describe_force_pi),
    "parallel": (ParallelForcePosition, ParallelParams(), describe_parallel),
    "impedance-ref": (ImpedanceRef, ImpedanceRefParams(), describe_impedance_ref),
    "adaptive-impedance": (AdaptiveImpedance, AdaptiveImpedanceParams(), describe_adaptive_impedance),
    "admittance-est": (AdmittanceEst, AdmittanceEstParams(), describe_admittance_est),
}
