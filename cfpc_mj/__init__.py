"""cfpc-bench: coupled force-position control (CFPC) vs hybrid force/position control (HFPC)
on a simulated UR5e grinding cell (MuJoCo) and on a real UR over RTDE."""

from .impedance import beta_max
from .regulator import weight_regulator

__all__ = ["beta_max", "weight_regulator"]
__version__ = "0.1.0"
