"""Multiple shooting: RK4 over one interval with exact sensitivities, vectorised over nodes.

For a model with ``f(x, u)`` and ``jacobians(x, u)`` (leading axes broadcast), the
interval map x_{k+1} = Phi(x_k, u_k) of ``substeps`` classical Runge–Kutta steps
with the input held constant is evaluated for all N intervals at once together
with A_k = dPhi/dx and B_k = dPhi/du (the chain rule through every stage). The
interval length h is one number or one per interval (a grid fixed in time, whose
first interval is shorter).
"""

from __future__ import annotations

import numpy as np


def linearize(model, x, u):
    """(f, df/dx, df/du) at (x, u); one call where the model offers ``linearize``."""
    fused = getattr(model, "linearize", None)
    if fused is not None:
        return fused(x, u)
    A, B = model.jacobians(x, u)
    return model.f(x, u), A, B


def _per_node(h, substeps: int, ndim: int):
    """h / substeps, shaped to broadcast against arrays with ``ndim`` axes per node."""
    dt = np.asarray(h, dtype=float) / substeps
    return dt.reshape(dt.shape + (1,) * ndim) if dt.ndim else dt


def rk4(model, x, u, h, substeps: int = 1) -> np.ndarray:
    """Phi(x, u): ``substeps`` RK4 steps of length h/substeps, u constant."""
    dt = _per_node(h, substeps, 1)
    for _ in range(substeps):
        k1 = model.f(x, u)
        k2 = model.f(x + 0.5 * dt * k1, u)
        k3 = model.f(x + 0.5 * dt * k2, u)
        k4 = model.f(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def rk4_with_sensitivities(model, x, u, h, substeps: int = 1):
    """Phi(x, u) and its Jacobians (A, B), vectorised over the leading axis.

    x: (N, nx), u: (N, nu), h: a number or (N,). Returns Phi (N, nx), A (N, nx, nx),
    B (N, nx, nu).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    n, nx = x.shape
    nu = u.shape[-1]
    dt, dS = _per_node(h, substeps, 1), _per_node(h, substeps, 2)
    Sx = np.broadcast_to(np.eye(nx), (n, nx, nx)).copy()
    Su = np.zeros((n, nx, nu))
    for _ in range(substeps):
        ks, kxs, kus = [], [], []
        xi, Sxi, Sui = x, Sx, Su
        for c in (0.0, 0.5, 0.5, 1.0):
            if ks:
                xi = x + c * dt * ks[-1]
                Sxi = Sx + c * dS * kxs[-1]
                Sui = Su + c * dS * kus[-1]
            fi, Ai, Bi = linearize(model, xi, u)
            ks.append(fi)
            kxs.append(Ai @ Sxi)
            kus.append(Ai @ Sui + Bi)
        x = x + dt / 6.0 * (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3])
        Sx = Sx + dS / 6.0 * (kxs[0] + 2.0 * kxs[1] + 2.0 * kxs[2] + kxs[3])
        Su = Su + dS / 6.0 * (kus[0] + 2.0 * kus[1] + 2.0 * kus[2] + kus[3])
    return x, Sx, Su


def simulate(model, x0, u, h, substeps: int = 1) -> np.ndarray:
    """Single-shooting rollout: states (N+1, nx) under inputs u (N, nu), h a number or (N,)."""
    u = np.asarray(u, dtype=float)
    hs = np.broadcast_to(np.asarray(h, dtype=float), u.shape[:1])
    xs = [np.asarray(x0, dtype=float)]
    for uk, hk in zip(u, hs):
        xs.append(rk4(model, xs[-1], uk, hk, substeps))
    return np.array(xs)
