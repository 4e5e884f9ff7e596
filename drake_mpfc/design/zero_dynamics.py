"""Numerics of zero dynamics along a path: solutions in time and periodic orbits in θ.

On the zero-path-error manifold the internal dynamics (4.45a) at ξ = 0 are an autonomous
ODE η' = β(0, η) in η = (θ, ψ, ...) with θ the path parameter. `simulate_zero_dynamics`
solves it from η(0), optionally until θ leaves a range; for a planar η = (θ, ψ) with
θ' ≠ 0, ψ is a function of θ with dψ/dθ = ψ'/θ', and along a path whose derivatives are
periodic in θ `periodic_orbit` finds the periodic solution of that scalar ODE (the limit
cycles of the ship, Fig. 4.3) as a fixed point of its Poincaré map.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["periodic_orbit", "simulate_zero_dynamics"]


def periodic_orbit(slope, theta0: float, span: float, psi0: float, num: int = 401,
                   periods: int = 3, rtol: float = 1e-11, atol: float = 1e-12,
                   tol: float = 1e-9, name: str = "ψ") -> np.ndarray:
    """The periodic solution ψ(θ) of dψ/dθ = slope(θ, ψ), slope periodic in θ with |span|.

    The scalar ODE is integrated from (θ0, ψ0) over [θ0, θ0 + span] (span < 0 integrates
    backwards, the direction in which the orbit attracts) up to ``periods`` times, each
    time from the end of the last, until ψ changes by at most ``tol`` over one period (the
    Poincaré map's fixed point), then once more on ``num`` points. Returns (num, 2) of
    (θ, ψ) in the order of integration. Raises RuntimeError if no fixed point is reached.
    """
    span = float(span)
    if not (np.isfinite(span) and span != 0.0):
        raise ValueError(f"span must be finite and nonzero, got {span}")
    psi = float(psi0)
    for _ in range(int(periods)):
        sol = solve_ivp(slope, (theta0, theta0 + span), [psi], method="DOP853", rtol=rtol,
                        atol=atol)
        change = float(sol.y[0, -1]) - psi
        psi = float(sol.y[0, -1])
        if abs(change) <= tol:
            break
    else:
        raise RuntimeError(f"no periodic orbit found: {name} changed by {change:.3g} rad over "
                           f"the last of {periods} periods")
    th = np.linspace(theta0, theta0 + span, int(num))
    sol = solve_ivp(slope, (theta0, theta0 + span), [psi], method="DOP853", rtol=rtol,
                    atol=atol, t_eval=th)
    return np.stack([sol.t, sol.y[0]], -1)


def simulate_zero_dynamics(rhs, eta0, t_final: float, num: int = 501, theta_range=None,
                           rtol: float = 1e-10, atol: float = 1e-9):
    """Solve η' = rhs(η) from η(0) on ``num`` times in [0, t_final] (DOP853).

    If ``theta_range`` = (lo, hi) is given the solution stops where θ = η[0] leaves it.
    Returns (t (k,), eta (k, len(η0))).
    """
    eta0 = np.asarray(eta0, dtype=float).reshape(-1)
    events = []
    if theta_range is not None:
        lo, hi = theta_range

        def leave(t, e):
            return (e[0] - lo) * (hi - e[0])

        leave.terminal = True
        events.append(leave)
    t_eval = np.linspace(0.0, t_final, int(num))
    sol = solve_ivp(lambda t, e: rhs(e), (0.0, t_final), eta0, method="DOP853", rtol=rtol,
                    atol=atol, t_eval=t_eval, events=events or None)
    return sol.t, sol.y.T
