"""Contact stiffness in physical units: static force / deflection matches k_e within 10%."""

import numpy as np
import pytest

from cfpc_mj import model as M
from cfpc_mj.backends.sim import SimBackend, true_surface
from cfpc_mj.kinematics import Kinematics
from cfpc_mj.path import tool_rotation
from cfpc_mj.scenario import load_scenario


def _scenario(name, k_e):
    base = load_scenario(name)
    d = base.model_dump()
    d["surface"]["k_e"] = k_e
    d["sensor"].update(noise_force=0.0, noise_torque=0.0)
    return type(base).model_validate(d)


@pytest.mark.parametrize("name", ["plane", "slope"])
@pytest.mark.parametrize("k_e", [5e3, 2e4])
@pytest.mark.parametrize("s", [-0.05, 0.04])
def test_static_force_over_deflection_is_k_e(name, k_e, s):
    scn = _scenario(name, k_e)
    kin = Kinematics()
    be = SimBackend(scn)
    surf = true_surface(scn)
    n = surf.normal(s)
    q = kin.solve_ik(np.array(M.HOME_Q), surf.point(s) - 0.001 * n, tool_rotation(surf, s))
    be.reset(q)
    for _ in range(1500):  # 3 s: settle
        be.command(q)
        be.step()
    r = be.read()
    p, _ = kin.tcp_pose(r.q)
    deflection = float((surf.point(s) - p) @ n)  # how far the tool tip is below the undeformed surface
    assert deflection > 1e-4
    assert r.f_true / deflection == pytest.approx(k_e, rel=0.10)
