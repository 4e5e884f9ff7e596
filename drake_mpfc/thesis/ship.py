"""The ship of Example 4.1 and Section 4.3.2: model (4.6), path (4.48), path following.

- `ship_path` is (4.48), `symbolic_ship_path` the same formula as a `SymbolicPath`;
  `SHIP_C1`, `SHIP_C2` its coefficients and `SHIP_PATH_PERIOD` = 2π/|c2| the period of p'.
- `ship_system` is (4.6) with the output y = (x1, x2) as a `SymbolicSystem`,
  `ship_symbolic_model` `ShipModel` from it, a `SymbolicPlantModel`.
- `ShipPathFollowing` is Section 4.3.2 in closed form: (4.39)-(4.47), the zero dynamics,
  their limit cycles and the data of Figs. 4.3 (`PhasePortrait`) and 4.4
  (`NominalSolution`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from drake_mpfc.design.followability import SingularDecouplingError
from drake_mpfc.design.symbolic_systems import SymbolicPath, SymbolicSystem, plant_variables
from drake_mpfc.design.zero_dynamics import periodic_orbit, simulate_zero_dynamics
from drake_mpfc.paths import FunctionPath
from drake_mpfc.plants.ship import ShipModel, ShipParameters
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.symbolic import ignore_fp_errors

__all__ = [
    "SHIP_C1",
    "SHIP_C2",
    "SHIP_PATH_PERIOD",
    "ship_path",
    "symbolic_ship_path",
    "ship_system",
    "ship_symbolic_model",
    "PhasePortrait",
    "NominalSolution",
    "ShipPathFollowing",
]

SHIP_C1 = -1e3
"""c1 of (4.48) [m]."""
SHIP_C2 = -1.5e-3
"""c2 of (4.48) [1/m]."""
SHIP_PATH_PERIOD = 2 * np.pi / abs(SHIP_C2)
"""The period 2π/|c2| ≈ 4189 m of p' for (4.48)."""


def ship_path(c1=SHIP_C1, c2=SHIP_C2, theta0=0.0, theta1=2e4) -> FunctionPath:
    """(4.48): p(θ) = (θ, c1 sin(c2 θ)) in metres.

    The thesis leaves θ unbounded (θ grows along the zero dynamics, Fig. 4.3); the default
    domain [0, 2e4] m covers 2e4 |c2| / (2π) ≈ 4.8 periods of 2π/|c2| ≈ 4189 m.
    """

    def fn(th):
        return th, c1 * np.sin(c2 * th)

    return FunctionPath(fn, (theta0, theta1), dim=2, name="ship (4.48)")


@functools.lru_cache(maxsize=8)
def symbolic_ship_path(**kwargs) -> SymbolicPath:
    """(4.48) from `ship_path` (same formula, same keyword arguments)."""
    return SymbolicPath.from_function_path(ship_path(**kwargs))


@ignore_fp_errors
def ship_system(model: ShipModel | None = None) -> SymbolicSystem:
    """The ship (4.6) with output y = (x1, x2), from the parameters of a `ShipModel`."""
    model = ShipModel() if model is None else model
    p = model.params
    x, u = plant_variables(model)
    c, s = np.cos(x[2]), np.sin(x[2])
    f = [p.w * c - p.L * p.w * x[3] * s, p.w * s + p.L * p.w * x[3] * c, x[3],
         (-x[3] + p.K * u[0]) / p.tau]
    return SymbolicSystem(f, x[:2], x, u, name="ship (4.6)")


def ship_symbolic_model(model: ShipModel | None = None) -> SymbolicPlantModel:
    """`ShipModel` from the expressions of `ship_system`: (4.6) with y = (x1, x2), the
    rudder bound of Section 5.2.3 and the model's names."""
    model = ShipModel() if model is None else model
    return ship_system(model).plant_model(model)


@dataclass(frozen=True)
class PhasePortrait:
    """Data of Fig. 4.3: the zero dynamics (4.45a) in the (θ, x3) plane."""

    theta: np.ndarray
    """Grid of θ, shape (n1,)."""
    x3: np.ndarray
    """Grid of x3, shape (n2,)."""
    field: np.ndarray
    """(θ', x3') of (4.45a) at ξ = 0 on the grid, shape (n2, n1, 2) (NaN where δ = 0)."""
    delta: np.ndarray
    """δ(x3, θ) (4.40) on the grid, shape (n2, n1)."""
    singular_curves: list
    """Curves δ = 0 as (m, 2) arrays of (θ, x3): x3 = φ(θ) ± π/2 + 2πk in the x3 range."""
    forward_cycle: np.ndarray
    """The stable oscillation of forward motion (δ > 0), (m, 2) of (θ, x3) on the θ range
    (None if the path's period is unknown)."""
    backward_cycle: np.ndarray
    """The oscillation of backward motion (δ < 0), (m, 2) of (θ, x3) on the θ range."""
    trajectories: list
    """Solutions of (4.45a): (t, eta (k, 2), sign of δ(η(0))) for each start."""


@dataclass(frozen=True)
class NominalSolution:
    """Data of Fig. 4.4: a solution of (4.45a) and the inputs (4.47) along it."""

    t: np.ndarray
    eta: np.ndarray
    """(θ, x3) at t, shape (n, 2)."""
    u: np.ndarray
    """u_P(t) (4.47), the rudder angle [rad]."""
    v: np.ndarray
    """v_P(t) (4.47) = θ''(t)."""
    theta_dot: np.ndarray
    """θ'(t) = w/δ (4.7a)."""
    delta: np.ndarray
    """δ(η(t)) (4.40), > 0 along forward motion."""


class ShipPathFollowing:
    """Path following of the ship, Section 4.3.2, in closed form.

    The augmented ship (4.37) with θ'' = v and e = (x1 - p1(θ), x2 - p2(θ)); coordinates
    ξ = (e1, e1', e2, e2') (4.41), η = (θ, x3) (4.43). ``path`` has
    ``derivatives(theta, order)`` (default: (4.48) as a `SymbolicPath`, θ unbounded);
    ``period`` is the period of p' (needed for the limit cycles; 2π/|c2| for (4.48)).
    All methods are vectorised over leading axes.
    """

    def __init__(self, params: ShipParameters | None = None, path=None, period=None):
        self.params = ShipParameters() if params is None else params
        if not isinstance(self.params, ShipParameters):
            raise TypeError(f"params must be ShipParameters, got {type(self.params).__name__}")
        if path is None:
            path = symbolic_ship_path()
            period = SHIP_PATH_PERIOD if period is None else period
        if getattr(path, "dim", None) != 2 or not hasattr(path, "derivatives"):
            raise ValueError("path must be a planar path (dim 2) with derivatives(theta, order)")
        if period is not None and not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be positive and finite, got {period}")
        self.path = path
        self.period = None if period is None else float(period)
        self._cycles: dict[int, np.ndarray] = {}
        p = self.params
        if math.isclose(p.tau, p.L):
            raise ValueError("(4.46) needs τ ≠ L")
        self.gamma = p.L * p.w * p.K / p.tau                                      # (4.39)
        self.a1 = p.w * (p.tau - p.L) / p.tau                                       # (4.46)
        self.a2 = p.K * p.L / (p.tau - p.L)
        self.a3 = p.L * p.tau / (p.tau - p.L)

    def _d(self, theta, order=2):
        return self.path.derivatives(np.asarray(theta, dtype=float), order)

    def delta(self, x3, theta) -> np.ndarray:
        """δ(x3, θ) = p1'(θ) cos x3 + p2'(θ) sin x3 (4.40); A is singular where δ = 0."""
        d1 = self._d(theta, 1)[1]
        return d1[..., 0] * np.cos(x3) + d1[..., 1] * np.sin(x3)

    def decoupling_matrix(self, x3, theta) -> np.ndarray:
        """A(x, z) = [[-γ sin x3, -p1'], [γ cos x3, -p2']] (4.39), shape (..., 2, 2)."""
        d1 = self._d(theta, 1)[1]
        x3, p1, p2 = np.broadcast_arrays(x3, d1[..., 0], d1[..., 1])
        return np.stack([np.stack([-self.gamma * np.sin(x3), -p1], -1),
                         np.stack([self.gamma * np.cos(x3), -p2], -1)], -2)

    def transverse_coordinates(self, x, z):
        """(ξ, η) = Φ~(x, z), (4.41) and (4.43); z = (θ, θ')."""
        x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
        p = self.params
        d = self._d(z[..., 0], 1)
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        xi = np.stack([x[..., 0] - d[0][..., 0],
                       p.w * c - p.L * p.w * x[..., 3] * s - d[1][..., 0] * z[..., 1],
                       x[..., 1] - d[0][..., 1],
                       p.w * s + p.L * p.w * x[..., 3] * c - d[1][..., 1] * z[..., 1]], -1)
        return xi, np.stack([z[..., 0], x[..., 2]], -1)

    def inverse(self, xi, eta):
        """(x, z) = Φ~^-1(ξ, η) (4.44), defined where δ(η) ≠ 0."""
        xi, eta = np.asarray(xi, dtype=float), np.asarray(eta, dtype=float)
        p = self.params
        d = self._d(eta[..., 0], 1)
        p1, p2 = d[1][..., 0], d[1][..., 1]
        c, s = np.cos(eta[..., 1]), np.sin(eta[..., 1])
        dl = p1 * c + p2 * s
        x4 = (p1 * (xi[..., 3] - p.w * s) + p2 * (p.w * c - xi[..., 1])) / (p.L * p.w * dl)
        theta_dot = (p.w - xi[..., 1] * c - xi[..., 3] * s) / dl
        x = np.stack([xi[..., 0] + d[0][..., 0], xi[..., 2] + d[0][..., 1], eta[..., 1], x4], -1)
        return x, np.stack([eta[..., 0], theta_dot], -1)

    def internal_dynamics(self, xi, eta) -> np.ndarray:
        """η' = β(ξ, η) (4.45a); at ξ = 0 the zero dynamics, equal to (4.7) of Example 4.1."""
        x, z = self.inverse(xi, eta)
        return np.stack([z[..., 1], x[..., 3]], -1)

    def zero_dynamics(self, eta) -> np.ndarray:
        """(4.45a) at ξ = 0: θ' = w/δ, x3' = (p2' cos x3 - p1' sin x3)/(L δ)."""
        return self.internal_dynamics(np.zeros(np.shape(eta)[:-1] + (4,)), eta)

    def inputs(self, xi, eta, gain=None):
        """(u, v) = A^-1(η)(k_P(ξ, η) + K ξ) (4.47); ξ = 0, K = 0 gives (u_P, v_P).

        Then (ξ2', ξ4') = K ξ (4.45b): K (2, 4) is the transversal feedback after (4.47).
        """
        xi, eta = np.asarray(xi, dtype=float), np.asarray(eta, dtype=float)
        beta = self.internal_dynamics(xi, eta)
        d = self._d(eta[..., 0], 2)
        c, s = np.cos(eta[..., 1]), np.sin(eta[..., 1])
        b1, b2 = beta[..., 0], beta[..., 1]
        k = np.stack([self.a1 * (b2 * s + self.a3 * b2 ** 2 * c) + d[2][..., 0] * b1 ** 2,
                      -self.a1 * (b2 * c - self.a3 * b2 ** 2 * s) + d[2][..., 1] * b1 ** 2], -1)
        if gain is not None:
            k = k + np.einsum("ij,...j->...i", np.asarray(gain, dtype=float).reshape(2, 4), xi)
        p1, p2 = d[1][..., 0], d[1][..., 1]
        dl = p1 * c + p2 * s
        self._check_regular(dl, np.hypot(p1, p2), eta)
        # A^-1 = 1/(γ δ) [[-p2', p1'], [-γ cos x3, -γ sin x3]], det A = γ δ.
        u = (-p2 * k[..., 0] + p1 * k[..., 1]) / (self.gamma * dl)
        v = (-c * k[..., 0] - s * k[..., 1]) / dl
        return u, v

    @staticmethod
    def _check_regular(dl, speed, eta):
        singular = np.asarray(np.abs(dl) <= 1e-12 * speed).reshape(-1)
        if singular.any():
            point = np.broadcast_to(eta, np.shape(dl) + (2,)).reshape(-1, 2)[np.argmax(singular)]
            raise SingularDecouplingError(
                f"decoupling matrix (4.39) singular, δ = 0 (4.40), at "
                f"theta = {point[0]:.6g}, x3 = {point[1]:.6g}")

    def exact_inputs(self, eta):
        """The exact path-following inputs (u_P, v_P) (4.47) on the zero-path-error manifold."""
        return self.inputs(np.zeros(np.shape(eta)[:-1] + (4,)), eta)

    def heading_slope(self, theta, x3) -> np.ndarray:
        """dx3/dθ along the zero dynamics: (p2' cos x3 - p1' sin x3)/(L w), regular at δ = 0."""
        d1 = self._d(theta, 1)[1]
        p = self.params
        return (d1[..., 1] * np.cos(x3) - d1[..., 0] * np.sin(x3)) / (p.L * p.w)

    def tangent_angle(self, theta) -> np.ndarray:
        """φ(θ) = atan2(p2', p1'), the heading of the path; δ = |p'| cos(x3 - φ)."""
        d1 = self._d(theta, 1)[1]
        return np.arctan2(d1[..., 1], d1[..., 0])

    def limit_cycle(self, direction: int = 1, theta0: float = 0.0, num: int = 401,
                    periods: int = 3, rtol: float = 1e-11) -> np.ndarray:
        """The periodic solution of the zero dynamics: (num, 2) of (θ, x3), θ ascending over
        [θ0, θ0 + P] (forward) or [θ0 - P, θ0] (backward), P the path's period.

        direction = +1: forward motion (δ > 0, heading near φ(θ)); -1: backward (δ < 0,
        heading near φ + π). Along (4.45a) x3 depends on θ through ``heading_slope``; that
        scalar ODE is integrated in the direction of motion, where its periodic orbit
        attracts, for ``periods`` periods (the Poincaré map's fixed point), then once more.
        """
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        if self.period is None:
            raise ValueError("limit_cycle needs the period of the path (ShipPathFollowing(period))")
        P = direction * self.period
        x3 = float(self.tangent_angle(theta0)) + (0.0 if direction == 1 else math.pi)
        out = periodic_orbit(self.heading_slope, theta0, P, x3, num, periods, rtol, name="x3")
        return out if direction == 1 else out[::-1]

    def _cycle_over(self, theta, direction):
        """The limit cycle's x3 at arbitrary θ (periodic continuation)."""
        if direction not in self._cycles:
            self._cycles[direction] = self.limit_cycle(direction, theta0=0.0, num=2001)
        cyc = self._cycles[direction]
        th_cyc = cyc[:, 0] if direction == 1 else cyc[:, 0] + self.period  # onto [0, P]
        return np.stack([theta, np.interp(np.mod(theta, self.period), th_cyc, cyc[:, 1])], -1)

    def simulate_zero_dynamics(self, eta0, t_final: float, num: int = 501,
                               theta_range=None, rtol: float = 1e-10):
        """Solve (4.45a) at ξ = 0 from η(0) in time; stops early if θ leaves ``theta_range``.

        Returns (t (k,), eta (k, 2)). Raises a `SingularDecouplingError` if δ(η(0)) = 0.
        """
        eta0 = np.asarray(eta0, dtype=float).reshape(2)
        speed = np.linalg.norm(self._d(eta0[0], 1)[1])
        self._check_regular(self.delta(eta0[1], eta0[0]), speed, eta0)
        return simulate_zero_dynamics(self.zero_dynamics, eta0, t_final, num, theta_range, rtol)

    def phase_portrait(self, theta_range=None, x3_range=(-math.pi / 2, 3 * math.pi / 2),
                       grid=(41, 41), starts=None, t_final: float = 3000.0) -> PhasePortrait:
        """The data of Fig. 4.3 (plotting is left to the caller).

        Defaults: θ over two periods from 0, x3 ∈ [-π/2, 3π/2] (holds both cycles), starts at
        θ = period/2 with headings on both sides of δ = 0.
        """
        if theta_range is None:
            if self.period is None:
                raise ValueError("give theta_range (the path's period is unknown)")
            theta_range = (0.0, 2.0 * self.period)
        th = np.linspace(*theta_range, grid[0])
        x3 = np.linspace(*x3_range, grid[1])
        TH, X3 = np.meshgrid(th, x3)
        dl = self.delta(X3, TH)
        with np.errstate(divide="ignore", invalid="ignore"):
            field = self.zero_dynamics(np.stack([TH, X3], -1))
        field[dl == 0] = np.nan
        th_fine = np.linspace(*theta_range, 20 * grid[0])
        phi = self.tangent_angle(th_fine)
        curves = []
        for offset in (math.pi / 2, -math.pi / 2):
            for k in range(-2, 3):
                c = phi + offset + 2 * math.pi * k
                inside = (c >= x3_range[0]) & (c <= x3_range[1])
                if inside.any():
                    curves.append(np.stack([th_fine[inside], c[inside]], -1))
        forward = backward = None
        if self.period is not None:
            forward = self._cycle_over(th_fine, 1)
            backward = self._cycle_over(th_fine, -1)
        if starts is None:
            mid = 0.5 * (theta_range[0] + theta_range[1])
            phi0 = float(self.tangent_angle(mid))
            starts = [(mid, phi0 + a) for a in (-1.2, -0.6, 0.6, 1.2, 2.2, math.pi, 4.1)]
        trajectories = []
        for eta0 in starts:
            t, eta = self.simulate_zero_dynamics(eta0, t_final, theta_range=theta_range)
            trajectories.append((t, eta, int(np.sign(self.delta(eta0[1], eta0[0])))))
        return PhasePortrait(th, x3, field, dl, curves, forward, backward, trajectories)

    def nominal_solution(self, t_final: float = 2000.0, eta0=None, num: int = 2001,
                         rtol: float = 1e-10) -> NominalSolution:
        """The data of Fig. 4.4: η(t) of (4.45a) for δ > 0 and (u_P, v_P) (4.47) along it.

        Default start: on the forward limit cycle at θ = 0.
        """
        if eta0 is None:
            eta0 = self.limit_cycle(1, theta0=0.0, num=2)[0]
        t, eta = self.simulate_zero_dynamics(eta0, t_final, num=num, rtol=rtol)
        u, v = self.exact_inputs(eta)
        return NominalSolution(t, eta, u, v, self.zero_dynamics(eta)[:, 0],
                               self.delta(eta[:, 1], eta[:, 0]))
