"""Math namespaces so every effect is written once and evaluates on numpy, floats or CasADi.

An effect receives `ops` and calls only what is defined here; `NUMPY` serves whole rides as arrays,
`SCALAR` one step of the forward simulation (plain floats are ~20x faster than 0-d numpy), and
`CASADI` the MPC's symbolic expressions.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np


def _np_where(cond: Any, a: Any, b: Any) -> Any:
    return np.where(cond, a, b)


def _scalar_where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


NUMPY = SimpleNamespace(
    name="numpy",
    sin=np.sin, cos=np.cos, sqrt=np.sqrt, abs=np.abs, atan=np.arctan, tanh=np.tanh, exp=np.exp,
    maximum=np.maximum, minimum=np.minimum, where=_np_where,
    lt=np.less, gt=np.greater, logical_and=np.logical_and,
)

SCALAR = SimpleNamespace(
    name="scalar",
    sin=math.sin, cos=math.cos, sqrt=math.sqrt, abs=abs, atan=math.atan, tanh=math.tanh, exp=math.exp,
    maximum=max, minimum=min, where=_scalar_where,
    lt=lambda a, b: a < b, gt=lambda a, b: a > b, logical_and=lambda a, b: a and b,
)


def _casadi_ns() -> SimpleNamespace:
    import casadi as ca

    return SimpleNamespace(
        name="casadi",
        sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt, abs=ca.fabs, atan=ca.atan, tanh=ca.tanh, exp=ca.exp,
        maximum=ca.fmax, minimum=ca.fmin, where=lambda c, a, b: ca.if_else(c, a, b),
        lt=lambda a, b: a < b, gt=lambda a, b: a > b, logical_and=ca.logic_and,
    )


class _LazyCasadi:
    """Imports CasADi only when the symbolic path is used (the CLI's `biro dem` needs none)."""

    _ns: SimpleNamespace | None = None

    def __getattr__(self, item: str) -> Any:
        if _LazyCasadi._ns is None:
            _LazyCasadi._ns = _casadi_ns()
        return getattr(_LazyCasadi._ns, item)


CASADI = _LazyCasadi()
