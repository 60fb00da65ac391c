"""The expected information of the next step's measurements and the objective
min_trace_covariance (issue #15). Pure numpy.

The model (an expected-information model). Agent i measures target j with the sensor model
`model` (swarm.measurement.MeasurementModel) when the target is inside its sensing band, with
the model's detection probability p_d; the band weight f_ij (eq. 9 with the cutoff, the weight
the guarantees count: exactly 0 outside the band whatever `sensing.cutoff` says, since no
measurement happens there) makes the count smooth inside the band. The information about
target j's position after the step is

    J_j(x) = P_j^-1 + p_d sum_i f_ij(x_i) I_ij(x_i),   I_ij = H^T R^-1 H at o_j - x_i,

with P_j the PRIOR covariance (the filter's prediction to the step's measurements), and the
objective is F(x) = sum_j tr(J_j(x)^-1), the expected sum of the posterior covariances' traces.

The planner's two models of F in the step dx (see docs/planner.md):
- SDP ("trace LMIs"): J_j linearised in dx as L is in eq. 12-13,
      J_j(dx) = J_j + sum_i sum_k dx_ik D_ijk,   D_ijk = p_d d(f_ij I_ij)/dx_ik,
  and sum_j tr(J_j(dx)^-1) minimised exactly (convex: tr_inv of an affine matrix), as
  min sum_j tr(T_j) s.t. [[T_j, I], [I, J_j(dx)]] >= 0 (Schur complement).
- SOCP ("linearised trace"): the second-order expansion of that model at dx = 0 with the
  cross-agent terms dropped:  F + grad . dx + 1/2 sum_i dx_i^T C_i dx_i, where
      grad_ik = -sum_j tr(P+_j^2 D_ijk)   (P+_j = J_j^-1; the exact gradient of F)
      C_i[k, l] = 2 sum_j tr(P+_j D_ijk P+_j D_ijl P+_j)   (Gauss-Newton, PSD)
  a linear cost and one d x d quadratic block per agent: the sparse cone program keeps its size.

Everything is computed on the agent-target pairs inside the band only (f_ij > 0): O(pairs d^3).
Derivatives: d(f I)/dx_i = (grad_i f) I - f dI/drel (rel = o_j - x_i). The information I per
model (swarm.measurement: the R^3 angle noise is isotropic on the sphere):
- position: I / sigma_p^2, constant;
- R^2 bearing / range_bearing: I = sum_c w_c a_c a_c^T over the components of h (range,
  azimuth), a_c = grad h_c, w_c = 1 / sigma_c^2, and dI/drel_k = sum_c w_c (A_c[:, k] a_c^T +
  a_c A_c[k, :]) with A_c = hess h_c;
- R^3 bearing: the closed form I = (I - u u^T) / (sigma_b^2 r^2) = (r^2 I - r r^T) /
  (sigma_b^2 r^4) (azimuth and elevation together: every direction across the line of sight,
  no pole on the target's vertical), dI/drel_k = [2 r_k I - (e_k r^T + r e_k^T)] /
  (sigma_b^2 r^4) - 4 r_k (r^2 I - r r^T) / (sigma_b^2 r^6); R^3 range_bearing adds
  r r^T / (sigma_r^2 r^2), derivative (e_k r^T + r e_k^T) / (sigma_r^2 r^2) -
  2 r_k r r^T / (sigma_r^2 r^4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.errors import InputError
from coordinator.solvers.data import TraceCost
from coordinator.weights import target_offsets

# Offsets shorter than this (and, in R^2, an azimuth's offset) are clamped: the sensor models
# are singular there, and the band keeps every measured pair away from them in any sane
# configuration. (The R^3 closed forms have no other pole.)
TINY = 1e-9


def prior_information(covariances: object, m: int, d: int) -> np.ndarray:
    """P^-1 (m, d, d) of the prior covariances (m, d, d): finite, symmetric, positive definite;
    an InputError naming `covariances` otherwise."""
    expect = f"({m}, {d}, {d}) finite symmetric positive definite prior covariances"
    if covariances is None:
        raise InputError(f"covariances: expected {expect} (objective min_trace_covariance), got None")
    try:
        p = np.array(covariances, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"covariances: expected {expect}, got {type(covariances).__name__}") from None
    if p.shape != (m, d, d):
        raise InputError(f"covariances: expected {expect}, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"covariances: expected {expect}, got non-finite entries")
    scale = np.abs(p).max(axis=(1, 2))
    if np.any(np.abs(p - p.transpose(0, 2, 1)).max(axis=(1, 2)) > 1e-9 * np.maximum(scale, 1e-300)):
        raise InputError(f"covariances: expected {expect}, got a non-symmetric matrix")
    p = 0.5 * (p + p.transpose(0, 2, 1))
    low, high = np.linalg.eigvalsh(p)[:, [0, -1]].T
    if np.any(low <= 1e-12 * high) or np.any(high <= 0.0):  # a condition number past 1e12 is singular here
        raise InputError(f"covariances: expected {expect}, got a matrix that is not positive definite")
    return _inv_spd(p)


def measurement_information(model, rel: np.ndarray) -> np.ndarray:
    """H^T R^-1 H (P, d, d) at offsets rel (P, d): the model's information (MeasurementModel.
    information) with the offsets clamped at TINY, so it is finite at the models' poles."""
    rel = np.asarray(rel, dtype=float)
    P, d = rel.shape
    if model.model == "position":
        return np.broadcast_to(np.eye(d) / model.sigma_position**2, (P, d, d)).copy()
    if d == 3:
        return _sphere(model, rel, derivatives=False)[0]
    a = np.stack(_components(model, rel, hessians=False)[0], axis=1)
    return np.einsum("pca,c,pcb->pab", a, 1.0 / model.noise_std(d) ** 2, a)


def measurement_derivatives(model, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(I (P, d, d), dI (P, d, d, d)): the information H^T R^-1 H of one measurement at offsets
    rel = target - sensor (P, d), and dI[p, k] = dI/drel_k (the derivative in the TARGET's
    position; the sensor's is -dI)."""
    rel = np.asarray(rel, dtype=float)
    P, d = rel.shape
    if model.model == "position":
        return measurement_information(model, rel), np.zeros((P, d, d, d))
    if d == 3:
        return _sphere(model, rel, derivatives=True)
    grads, hesses = _components(model, rel)
    w = 1.0 / model.noise_std(d) ** 2
    a, h = np.stack(grads, axis=1), np.stack(hesses, axis=1)  # (P, c, d), (P, c, d, d)
    info = np.einsum("pca,c,pcb->pab", a, w, a)
    half = np.einsum("pcak,c,pcb->pkab", h, w, a)
    return info, half + half.transpose(0, 1, 3, 2)


def _sphere(model, rel: np.ndarray, derivatives: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """R^3 angle models in closed form, r = |rel| clamped at TINY: the two angles' (isotropic)
    information A = (r^2 I - r r^T) / (sigma_b^2 r^4) = (I - u u^T) / (sigma_b^2 r^2), plus
    for range_bearing B = r r^T / (sigma_r^2 r^2); and (derivatives) their derivatives in rel_k,
        dA_k = [2 r_k I - (e_k r^T + r e_k^T)] / (sigma_b^2 r^4) - 4 r_k A / r^2,
        dB_k = (e_k r^T + r e_k^T) / (sigma_r^2 r^2) - 2 r_k B / r^2.
    (info (P, 3, 3), dinfo (P, 3, 3, 3) or None)."""
    eye = np.eye(3)
    r2 = np.maximum(np.einsum("pi,pi->p", rel, rel), TINY * TINY)[:, None, None]
    outer = rel[:, :, None] * rel[:, None, :]
    sb2 = model.sigma_bearing**2
    ang = (r2 * eye - outer) / (sb2 * r2 * r2)
    ranged = outer / (model.sigma_range**2 * r2) if model.model == "range_bearing" else None
    info = ang if ranged is None else ang + ranged
    if not derivatives:
        return info, None
    rk = rel[:, :, None, None]  # (P, k, 1, 1)
    # sym[p, k] = e_k r^T + r e_k^T
    sym = eye[None, :, :, None] * rel[:, None, None, :] + rel[:, None, :, None] * eye[None, :, None, :]
    r2k = r2[:, None]  # (P, 1, 1, 1)
    dinfo = (2.0 * rk * eye - sym) / (sb2 * r2k * r2k) - 4.0 * rk * ang[:, None] / r2k
    if ranged is not None:
        dinfo += sym / (model.sigma_range**2 * r2k) - 2.0 * rk * ranged[:, None] / r2k
    return info, dinfo


def _components(model, rel: np.ndarray, hessians: bool = True) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """R^2: gradients (P, 2) and Hessians (P, 2, 2) of the components of h, in the model's
    order ([range,] azimuth), w.r.t. rel; offsets clamped at TINY (hessians=False: the
    gradients only)."""
    P, d = rel.shape
    r = np.maximum(np.linalg.norm(rel, axis=1), TINY)
    u = rel / r[:, None]
    eye = np.eye(d)
    grads, hesses = [], []
    if model.model == "range_bearing":
        grads.append(u)
        if hessians:
            hesses.append((eye - u[:, :, None] * u[:, None, :]) / r[:, None, None])
    x, y = rel[:, 0], rel[:, 1]
    rho = np.maximum(np.hypot(x, y), TINY)
    rho2 = rho * rho
    az = np.zeros((P, d))
    az[:, 0], az[:, 1] = -y / rho2, x / rho2
    grads.append(az)
    if hessians:
        haz = np.zeros((P, d, d))
        rho4 = rho2 * rho2
        haz[:, 0, 0], haz[:, 1, 1] = 2.0 * x * y / rho4, -2.0 * x * y / rho4
        haz[:, 0, 1] = haz[:, 1, 0] = (y * y - x * x) / rho4
        hesses.append(haz)
    return grads, hesses


def exact_trace(x: np.ndarray, o: np.ndarray, band_f: np.ndarray, prior_info: np.ndarray, model) -> float:
    """F(x) = sum_j tr(J_j(x)^-1) at agents x (n, d) with the band weights band_f (n, m) at x."""
    agent, target = np.nonzero(band_f > 0.0)
    info = prior_info.copy()
    if agent.size:
        w = model.detection * band_f[agent, target]
        i_p = measurement_information(model, o[target] - x[agent])
        _add_at(info, target, w[:, None, None] * i_p)
    return float(np.trace(_inv_spd(info), axis1=1, axis2=2).sum())


@dataclass(frozen=True)
class Expansion:
    """The expected information at x and its derivatives (module docstring)."""

    value: float  # F(x) = sum_j tr(P+_j)
    prior: np.ndarray  # (m, d, d) the prior information P_j^-1
    j0: np.ndarray  # (m, d, d) J_j(x)
    post: np.ndarray  # (m, d, d) P+_j = J_j^-1
    agent: np.ndarray  # (P,) the pairs inside the band
    target: np.ndarray  # (P,)
    dj: np.ndarray  # (P, d, d, d) dj[p, k] = p_d d(f I)/dx_{agent_p, k}
    grad: np.ndarray  # (n, d) dF/dx
    curv: np.ndarray  # (n, d, d) the Gauss-Newton blocks C_i

    def linear_j(self, dx: np.ndarray) -> np.ndarray:
        """J_j(dx) (m, d, d), the information linearised in dx (n, d)."""
        out = self.j0.copy()
        if self.agent.size:
            _add_at(out, self.target, np.einsum("pkab,pk->pab", self.dj, dx[self.agent]))
        return out

    def model_value(self, dx: np.ndarray, formulation: str) -> float:
        """The formulation's model of F at the step dx: sum_j tr(J_j(dx)^-1) (SDP; inf where a
        J_j(dx) is not positive definite) or F + grad . dx + 1/2 sum_i dx_i^T C_i dx_i (SOCP)."""
        if formulation == "socp":
            return float(self.value + np.sum(self.grad * dx) + 0.5 * np.einsum("ik,ikl,il->", dx, self.curv, dx))
        j = self.linear_j(dx)
        j = 0.5 * (j + j.transpose(0, 2, 1))
        if np.any(np.linalg.eigvalsh(j)[:, 0] <= 0.0):
            return float("inf")
        return float(np.trace(np.linalg.inv(j), axis1=1, axis2=2).sum())

    def terms(self, formulation: str) -> TraceCost:
        """The solvers' record (coordinator.solvers.data.TraceCost), normalised by F(x): the
        SOCP's grad / F and C / F; the SDP's J_j and D_ijk scaled by s_j = tr(J_j) / d (each
        J_j(dx) ~ I) with cost weights 1 / (s_j F), so the cost at dx = 0 is 1."""
        d = self.j0.shape[1]
        if formulation == "socp":
            return TraceCost(grad=self.grad / self.value, curv=self.curv / self.value)
        s = np.trace(self.j0, axis1=1, axis2=2) / d
        return TraceCost(j0=self.j0 / s[:, None, None], agent=self.agent, target=self.target,
                         dj=self.dj / s[self.target, None, None, None], weight=1.0 / (s * self.value))


def expand(x: np.ndarray, o: np.ndarray, band, prior_info: np.ndarray, model) -> Expansion:
    """The Expansion at agents x (n, d), targets o (m, d); band: the band weights at x with
    their gradient (coordinator.weights.Weights, f (n, m), g (n, m, d))."""
    n, d = x.shape
    agent, target = np.nonzero(band.f > 0.0)
    j0 = prior_info.copy()
    dj = np.zeros((agent.size, d, d, d))
    if agent.size:
        f = band.f[agent, target]
        g = band.g[agent, target]  # (P, d)
        info, dinfo = measurement_derivatives(model, o[target] - x[agent])
        _add_at(j0, target, model.detection * f[:, None, None] * info)
        # d(f I)/dx_i = g I - f dI/drel
        dj = model.detection * (g[:, :, None, None] * info[:, None] - f[:, None, None, None] * dinfo)
    post = _inv_spd(j0)
    grad = np.zeros((n, d))
    curv = np.zeros((n, d, d))
    if agent.size:
        p = post[target][:, None]  # (P, 1, d, d)
        _add_at(grad, agent, -(dj * (p @ p)).sum(axis=(2, 3)))  # -tr(P+^2 D_k), D_k and P+ symmetric
        pdp = p @ dj @ p  # P+ D_k P+
        dp = dj @ p  # D_l P+
        # tr(P+ D_k P+ D_l P+) = sum_ab (P+ D_k P+)_ab (D_l P+)_ba
        _add_at(curv, agent, 2.0 * np.einsum("pkab,plba->pkl", pdp, dp))
    value = float(np.trace(post, axis1=1, axis2=2).sum())
    return Expansion(value=value, prior=prior_info, j0=j0, post=post, agent=agent, target=target, dj=dj, grad=grad,
                     curv=0.5 * (curv + curv.transpose(0, 2, 1)))


def _inv_spd(a: np.ndarray) -> np.ndarray:
    """Inverses of symmetric positive definite matrices (m, d, d), symmetrised."""
    inv = np.linalg.inv(a)
    return 0.5 * (inv + inv.transpose(0, 2, 1))


def _add_at(out: np.ndarray, index: np.ndarray, values: np.ndarray) -> None:
    """out[index[p]] += values[p] (repeated indices add up); faster than np.add.at for few rows."""
    if index.size == 0:
        return
    if out.shape[0] <= 16:
        for j in np.unique(index):
            out[j] += values[index == j].sum(axis=0)
    else:
        flat = out.reshape(out.shape[0], -1)
        vals = values.reshape(values.shape[0], -1)
        for c in range(flat.shape[1]):
            flat[:, c] += np.bincount(index, weights=vals[:, c], minlength=out.shape[0])
