"""Elementary functions that work on numpy arrays and on CasADi expressions alike.

Geometry and the neural networks are written once against this small namespace, so the planner's
symbolic graph and the numpy evaluator compute the very same formulas.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)

NUMPY_OPS = SimpleNamespace(
    atan2=np.arctan2, sqrt=np.sqrt, tanh=np.tanh, cos=np.cos, sin=np.sin, exp=np.exp, log=np.log
)
CASADI_OPS = SimpleNamespace(
    atan2=ca.atan2, sqrt=ca.sqrt, tanh=ca.tanh, cos=ca.cos, sin=ca.sin, exp=ca.exp, log=ca.log
)


def is_symbolic(*values: Any) -> bool:
    """Return True if any of ``values`` is a CasADi SX, MX or DM object."""
    return any(isinstance(v, _CASADI_TYPES) for v in values)


def ops_for(*values: Any) -> SimpleNamespace:
    """Pick the CasADi namespace if any argument is a CasADi object, else numpy's."""
    return CASADI_OPS if is_symbolic(*values) else NUMPY_OPS
