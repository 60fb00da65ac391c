"""The result type and the input checks shared by the fast SOCP solver and its cvxpy references."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.errors import InputError


@dataclass(frozen=True)
class FastSocpResult:
    """dx (n, d) steps (length, |dx_i| <= rho_i); s: the value dx achieves; status "optimal" or
    "infeasible" (enforce, optimum < margin - tol; dx, s: the max-s step); iterations; lam (m,)
    dual target weights (simplex); gap: certified bound on optimum - s."""

    dx: np.ndarray
    s: float
    status: str
    iterations: int
    lam: np.ndarray
    gap: float = 0.0


def validate(f, G, rho, margin, tol):
    """Convert and check the inputs; raise InputError (a ValueError) naming the argument."""
    f, G, rho = (np.asarray(a, dtype=float) for a in (f, G, rho))
    n, m = f.shape if f.ndim == 2 and min(f.shape) >= 1 else (0, 0)
    for name, arr, ok in (("f", f, n > 0), ("G", G, G.ndim == 3 and G.shape[:2] == (n, m)),
                          ("rho", rho, rho.shape == (n,))):
        if not ok or min(arr.shape, default=0) < 1:
            raise InputError(f"{name}: bad shape {arr.shape} (f (n, m), G (n, m, d), rho (n,))")
        if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):  # fast path: one sum
            raise InputError(f"{name}: contains non-finite values")
    for name, bad in (("rho: step radii must be >= 0", np.any(rho < 0)),
                      (f"margin: must be finite, got {margin!r}", not np.isfinite(margin)),
                      (f"tol: must be positive and finite, got {tol!r}", not 0 < tol < np.inf)):
        if bad:
            raise InputError(name)
    return f, G, rho
