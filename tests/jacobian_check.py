"""One finite-difference Jacobian check on the manifold, used by every Jacobian test."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin


def finite_difference_jacobian(
    model: pin.Model, q: np.ndarray, f: Callable[[np.ndarray], np.ndarray], h: float = 1e-6
) -> np.ndarray:
    """Central differences along each tangent direction: (f(q ⊕ h e_i) − f(q ⊖ h e_i)) / 2h."""
    f0 = np.asarray(f(q))
    out = np.zeros((f0.size, model.nv))
    for i in range(model.nv):
        e = np.zeros(model.nv)
        e[i] = h
        fp = np.asarray(f(pin.integrate(model, q, e))).ravel()
        fm = np.asarray(f(pin.integrate(model, q, -e))).ravel()
        out[:, i] = (fp - fm) / (2 * h)
    return out
