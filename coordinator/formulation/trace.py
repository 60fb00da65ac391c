"""The objective min_trace_covariance in the cvxpy program (the reference every fast path is
tested against), from the normalised model of coordinator.solvers.data.TraceCost:

- SDP ("trace LMIs"): per target a symmetric T_j (d, d) and the Schur-complement LMI
      [[T_j, I], [I, J_j(dx)]] >= 0   <=>   T_j >= J_j(dx)^-1   (J_j(dx) > 0),
  J_j(dx) = trace_j0_j + reshape(trace_g_j @ vec(dx)) (the information linearised in dx, as L is
  in eq. 12-13); cost sum_j trace_w_j tr(T_j) = sum_j w_j tr(J_j(dx)^-1) at the optimum.
- SOCP ("linearised trace"): cost trace_grad . dx + 1/2 sum_i ||L_i^T dx_i||^2 with
  L_i L_i^T = C_i the agent's Gauss-Newton block (parameters trace_l_{b}_{a} (n,) = L_i[b, a]).

Parameters (DPP): their neutral values (trace_w = 0, trace_j0 = I, trace_g = 0; trace_grad = 0,
trace_l = 0) make the cost 0 and every LMI feasible, which is how the planner switches the
objective off while a guarantee is acquired.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from coordinator.formulation.base import Context


def add_trace(ctx: Context) -> cp.Expression:
    """The objective's cost (and, for the SDP, its LMIs, appended to ctx.constraints)."""
    n, m, d = ctx.n, ctx.m, ctx.d
    if ctx.formulation == "socp":
        cost = cp.sum(cp.multiply(ctx.param("trace_grad", (n, d), neutral=0.0), ctx.dx))
        for a in range(d):
            z = sum(cp.multiply(ctx.param(f"trace_l_{b}_{a}", (n,), neutral=0.0), ctx.dx[:, b]) for b in range(d))
            cost = cost + 0.5 * cp.sum_squares(z)
        return cost
    flat = cp.vec(ctx.dx, order="F")  # dx[i, k] at k n + i
    eye = np.eye(d)
    traces = []
    for j in range(m):
        tj = cp.Variable((d, d), symmetric=True, name=f"trace_T_{j}")
        lin = ctx.param(f"trace_j0_{j}", (d, d), neutral=eye) + cp.reshape(
            ctx.param(f"trace_g_{j}", (d * d, n * d), neutral=0.0) @ flat, (d, d), order="F")
        block = cp.bmat([[tj, eye], [eye, lin]])
        ctx.constraints.append(0.5 * (block + block.T) >> 0)
        traces.append(cp.trace(tj))
    return ctx.param("trace_w", (m,), nonneg=True, neutral=0.0) @ cp.hstack(traces)


def trace_values(trace, n: int, m: int, d: int, formulation: str) -> dict[str, np.ndarray]:
    """The Parameter values of add_trace for a TraceCost (None: the neutral values, cost 0)."""
    if trace is None:
        return {}
    if formulation == "socp":
        out = {"trace_grad": np.asarray(trace.grad, dtype=float)}
        vals, vecs = np.linalg.eigh(trace.curv)
        root = vecs * np.sqrt(np.maximum(vals, 0.0))[:, None, :]  # L_i = V sqrt(lambda): L L^T = C_i
        out.update({f"trace_l_{b}_{a}": np.ascontiguousarray(root[:, b, a]) for a in range(d) for b in range(d)})
        return out
    dense = trace.dense_j(n)  # (m, d, d, n, d)
    out = {"trace_w": np.asarray(trace.weight, dtype=float)}
    for j in range(m):
        out[f"trace_j0_{j}"] = np.asarray(trace.j0[j], dtype=float)
        out[f"trace_g_{j}"] = dense[j].transpose(1, 0, 3, 2).reshape(d * d, n * d)
    return out
