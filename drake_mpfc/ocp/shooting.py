"""Multiple shooting: RK4 over one interval with exact sensitivities, vectorised over nodes.

For a model with ``f(x, u)`` and ``jacobians(x, u)`` (leading axes broadcast), the
interval map x_{k+1} = Phi(x_k, u_k) of ``substeps`` classical Runge–Kutta steps
with the input held constant is evaluated for all N intervals at once together
with A_k = dPhi/dx and B_k = dPhi/du (the chain rule through every stage). The
interval length h is one number or one per interval (a grid fixed in time, whose
first interval is shorter).

Structure is used where a model declares it: a model with ``parts`` (decoupled
subsystems side by side, e.g. plant and timing law (5.17)) is integrated part by part
(RK4's stages do not mix them), and a linear model with ``constant_jacobians()``
(A, B) has the constant interval map of RK4 applied to x' = A x + B u. A model with
``batched_stages = True`` (one whose every call has a fixed cost, e.g. a compiled
program's few hundred numpy operations) has the four stage points found by ``f`` first
and their Jacobians taken in one call on all 4 N points.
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


_LINEAR_MAPS: dict = {}  # (A, B, h, substeps) -> (Ad, Bd): the grids repeat from sample to sample


def _linear_maps(A, B, h, substeps: int):
    """Phi = Ad x + Bd u of RK4 on x' = A x + B u, per interval length: (..., n, n), (..., n, m)."""
    hs = np.asarray(h, dtype=float)
    key = (A.tobytes(), B.tobytes(), A.shape, B.shape, hs.shape, hs.tobytes(), substeps)
    maps = _LINEAR_MAPS.get(key)
    if maps is None:
        if len(_LINEAR_MAPS) > 64:
            _LINEAR_MAPS.clear()
        maps = _LINEAR_MAPS[key] = _compute_linear_maps(A, B, hs, substeps)
    return maps


def _compute_linear_maps(A, B, hs, substeps: int):
    values, index = np.unique(hs.reshape(-1), return_inverse=True)
    n = A.shape[0]
    Ads, Bds = [], []
    for hv in values:
        dt = hv / substeps
        dA = dt * A
        # One RK4 step on x' = A x + B u: x+ = M x + dt S B u with
        # M = sum_{j<=4} (dt A)^j / j!, S = sum_{j<=3} (dt A)^j / (j+1)!.
        term, M, S = np.eye(n), np.eye(n), np.eye(n)
        for j in range(1, 5):
            term = term @ dA / j
            M = M + term
            if j < 4:
                S = S + term / (j + 1)
        Ad, Bd = np.eye(n), np.zeros_like(B)
        for _ in range(substeps):
            Ad, Bd = M @ Ad, M @ Bd + dt * S @ B
        Ads.append(Ad)
        Bds.append(Bd)
    Ad, Bd = np.array(Ads)[index], np.array(Bds)[index]
    Ad, Bd = Ad.reshape(hs.shape + A.shape), Bd.reshape(hs.shape + B.shape)
    Ad.setflags(write=False)
    Bd.setflags(write=False)
    return Ad, Bd


def _structured(model, x, u, h, substeps, sensitivities: bool):
    """RK4 through a model's declared structure (see the module docstring), or None."""
    parts = getattr(model, "parts", None)
    if parts is not None:
        (a, na, ma), (b, nb, mb) = parts
        xa, xb, ua, ub = x[..., :na], x[..., na:], u[..., :ma], u[..., ma:]
        if not sensitivities:
            return np.concatenate([rk4(a, xa, ua, h, substeps), rk4(b, xb, ub, h, substeps)],
                                  axis=-1)
        Pa, Aa, Ba = rk4_with_sensitivities(a, xa, ua, h, substeps)
        Pb, Ab, Bb = rk4_with_sensitivities(b, xb, ub, h, substeps)
        lead = Pa.shape[:-1]
        A = np.zeros(lead + (na + nb, na + nb))
        B = np.zeros(lead + (na + nb, ma + mb))
        A[..., :na, :na], A[..., na:, na:] = Aa, Ab
        B[..., :na, :ma], B[..., na:, ma:] = Ba, Bb
        return np.concatenate([Pa, Pb], axis=-1), A, B
    constant = getattr(model, "constant_jacobians", None)
    if constant is not None:
        Ac, Bc = constant()
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        hs = np.broadcast_to(np.asarray(h, dtype=float), lead) if np.ndim(h) else h
        Ad, Bd = _linear_maps(Ac, Bc, hs, substeps)
        Phi = (Ad @ x[..., None])[..., 0] + (Bd @ u[..., None])[..., 0]
        if not sensitivities:
            return Phi
        return (Phi, np.broadcast_to(Ad, lead + Ac.shape).copy(),
                np.broadcast_to(Bd, lead + Bc.shape).copy())
    return None


def rk4(model, x, u, h, substeps: int = 1) -> np.ndarray:
    """Phi(x, u): ``substeps`` RK4 steps of length h/substeps, u constant."""
    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    out = _structured(model, x, u, h, substeps, False)
    if out is not None:
        return out
    dt = _per_node(h, substeps, 1)
    for _ in range(substeps):
        k1 = model.f(x, u)
        k2 = model.f(x + 0.5 * dt * k1, u)
        k3 = model.f(x + 0.5 * dt * k2, u)
        k4 = model.f(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def substeps_over(span: float, h: float, substeps: int = 1) -> int:
    """RK4 steps over a time ``span`` at the density of ``substeps`` per interval h (at
    least one)."""
    return max(1, int(np.ceil(substeps * span / h - 1e-9)))


def rk4_over(model, x, u, span: float, h: float, substeps: int = 1) -> np.ndarray:
    """Phi over a time ``span`` other than the interval h, u constant: RK4 at the step
    density of the OCP (`substeps_over`), e.g. over δ or a part of an interval."""
    return rk4(model, x, u, span, substeps_over(span, h, substeps))


def rk4_with_sensitivities(model, x, u, h, substeps: int = 1):
    """Phi(x, u) and its Jacobians (A, B), vectorised over the leading axis.

    x: (N, nx), u: (N, nu), h: a number or (N,). Returns Phi (N, nx), A (N, nx, nx),
    B (N, nx, nu).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    out = _structured(model, x, u, h, substeps, True)
    if out is not None:
        return out
    n, nx = x.shape
    nu = u.shape[-1]
    dt, dS = _per_node(h, substeps, 1), _per_node(h, substeps, 2)
    Sx = np.broadcast_to(np.eye(nx), (n, nx, nx)).copy()
    Su = np.zeros((n, nx, nu))
    batched = getattr(model, "batched_stages", False)
    for _ in range(substeps):
        ks, kxs, kus = [], [], []
        if batched:  # the stage points by f alone, their Jacobians in one call
            points = [x]
            for c in (0.5, 0.5, 1.0):
                ks.append(model.f(points[-1], u))
                points.append(x + c * dt * ks[-1])
            F, A4, B4 = linearize(model, np.concatenate(points), np.concatenate([u] * 4))
            ks.append(F[3 * n:])
            jacobians = list(zip(A4.reshape(4, n, nx, nx), B4.reshape(4, n, nx, nu)))
        xi, Sxi, Sui = x, Sx, Su
        for i, c in enumerate((0.0, 0.5, 0.5, 1.0)):
            if i:
                Sxi = Sx + c * dS * kxs[-1]
                Sui = Su + c * dS * kus[-1]
            if batched:
                Ai, Bi = jacobians[i]
            else:
                if i:
                    xi = x + c * dt * ks[-1]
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
