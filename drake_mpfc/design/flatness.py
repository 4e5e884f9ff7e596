"""Optimal exact feedforward path following of flat systems (Section 4.4).

- `FlatSystem` is a flat system given by its flat parametrisations x = Φ(y, ..., y^(k-1))
  (4.49b) and u = Ψ(y, ..., y^(k)) (4.49c), explicit or implicit (`ImplicitEquation`: part of
  the state solves a scalar equation, as c_B of the Van de Vusse reactor), with the region
  where the parametrisation is valid. `VanDeVusseFlat` (4.63)/(4.64), `CarFlat` (Example 4.3)
  and `TwoLinkArmFlat` (y = q, Ψ the inverse dynamics) are the thesis's systems.
- `PathProjection` is the projection (4.55)/(4.56) onto the single-input chain along a path:
  z = (θ, θ', ..., θ^(n-1)), y^(j) = d^j/dt^j p(θ(t)) (4.53), x = Φ(z), u = Ψ(z) with exact
  Jacobians (first-order jets through the path derivatives, the maps and, for implicit
  maps, the implicit-function theorem).
- `steady_state_consistency` checks Definition 4.4 along a path and says where it fails;
  `input_scaling` checks the input scaling property (4.60).
- `MinimumTimeFeedforward` is the OCP (4.57) with F = 0 on the SQP core (Clarabel): free end
  time by time scaling, z2 >= 0, rest-to-rest end conditions, u = Ψ(z) ∈ U, x = Φ(z) ∈ X,
  v ∈ V; its `FeedforwardSolution` gives z(t), x(t), u(t) exactly between the grid points.

Jet conventions: a flat map receives Y with Y[i][j] = y_i^(j) as numpy arrays or as
`drake_mpfc.jets.Jet` objects (Taylor series in the decision variables, one direction per
variable) and must use numpy ufuncs and arithmetic only, like a `FunctionPath` formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

from drake_mpfc.bounds import Box
from drake_mpfc.jets import Jet
from drake_mpfc.ocp.problem import OCP, NodeConstraint, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEquality
from drake_mpfc.ocp.sqp import OCPSolution, SQPOptions, SQPSolver
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.plants.van_de_vusse import VanDeVusseModel

__all__ = [
    "PathValidityError",
    "PathConsistencyError",
    "ImplicitEquation",
    "FlatSystem",
    "VanDeVusseFlat",
    "CarFlat",
    "TwoLinkArmFlat",
    "output_derivatives",
    "ProjectedMaps",
    "PathProjection",
    "ConsistencyViolation",
    "SteadyStateConsistency",
    "steady_state_consistency",
    "InputScaling",
    "input_scaling",
    "chain_flow",
    "MinimumTimeFeedforward",
    "FeedforwardSolution",
]


class PathValidityError(ValueError):
    """The path leaves the flat parametrisation's domain of validity, or the parametrisation
    is singular on it; ``theta`` is the first such path parameter, ``reason`` says why."""

    def __init__(self, message: str, theta: float, reason: str):
        super().__init__(message)
        self.theta, self.reason = float(theta), reason


class PathConsistencyError(ValueError):
    """The path is not steady-state consistent (Definition 4.4); ``report`` says where."""

    def __init__(self, message: str, report: SteadyStateConsistency):
        super().__init__(message)
        self.report = report


# ----------------------------------------------------------------------------- jets helpers

def _value(a):
    """The value of a jet (direction 0) or the array itself."""
    return a.c[0, 0] if isinstance(a, Jet) else a


def _coefficients(comp, K: int, D: int, M: int) -> np.ndarray:
    """Taylor coefficients (K+1, D, M) of a component (jet, array or number)."""
    out = np.zeros((K + 1, D, M))
    if isinstance(comp, Jet):
        out[: comp.c.shape[0]] = comp.c[: K + 1]
    else:
        out[0] = np.asarray(comp, dtype=float)
    return out


def _seed_jets(values, directions, order: int = 1) -> list:
    """Jets q_i(ε) = values_i + directions[:, i] ε of the given order, shape (D, M).

    values (M, m), directions (D, m): direction d of every jet is row d (the identity gives
    gradients).
    """
    values = np.atleast_2d(values)
    E = np.asarray(directions, dtype=float)
    out = []
    for i in range(values.shape[1]):
        c = np.zeros((order + 1, E.shape[0], values.shape[0]))
        c[0] = values[:, i]
        if order >= 1:
            c[1] = E[:, i][:, None]
        out.append(Jet(c))
    return out


def _taylor_compose(d: np.ndarray, delta, K: int):
    """f(θ0 + δ) = Σ_j f^(j)(θ0) δ^j / j! for the rows d[j] = f^(j)(θ0), δ a jet or 0."""
    if not isinstance(delta, Jet) or K == 0:
        return d[0]
    out, power = d[0], 1.0
    for j in range(1, K + 1):
        power = power * delta
        out = out + d[j] * power / math.factorial(j)
    return out


def output_derivatives(P, Z, order: int):
    """y^(k) = d^k/dt^k p(θ(t)), k = 0..order (4.53), by composing Taylor series in t.

    P[i][r] = p_i^(r)(θ), Z[j] = θ^(j) (arrays or jets), r, j = 0..order. With
    δ(t) = Σ_{j>=1} θ^(j) t^j / j!, p_i(θ(t)) = Σ_r p_i^(r)(θ) δ(t)^r / r!, so
    y_i^(k) = k! Σ_{r<=k} p_i^(r) / r! [t^k] δ^r. Returns Y[i][k].
    """
    d = [0.0] + [Z[j] / math.factorial(j) for j in range(1, order + 1)]
    powers = [[1.0] + [0.0] * order]  # powers[r][k] = [t^k] δ^r
    for r in range(1, order + 1):
        prev = powers[-1]
        powers.append([0.0] * r + [sum(d[l] * prev[k - l] for l in range(1, k - r + 2))
                                   for k in range(r, order + 1)])
    return [[math.factorial(k) * sum(Pi[r] * powers[r][k] / math.factorial(r)
                                     for r in range(k + 1)) for k in range(order + 1)]
            for Pi in P]


# ----------------------------------------------------------------------------- flat systems

@dataclass(frozen=True)
class ImplicitEquation:
    """A scalar unknown w of the parametrisation that solves G(w, Y) = 0.

    ``residual(w, Y)`` is G (ufuncs only: it is differentiated by jets), ``solve(Y)`` returns
    w for arrays Y (the branch the system uses). dw/dY = -G_Y / G_w (implicit-function
    theorem); G_w = 0 is a singular parametrisation.
    """

    residual: Callable
    solve: Callable
    name: str = "w"


class FlatSystem:
    """A flat system (Definition 4.3) by its parametrisations Φ (4.49b) and Ψ (4.49c).

    Subclasses set ``model`` (the `PlantModel`), ``orders`` = (k_1, ..., k_ny), the highest
    derivative of each flat output in Ψ, and implement ``state(Y, w)`` and ``input(Y, w)``
    returning nx and nu components; ``implicit`` (an `ImplicitEquation`) or None for
    explicit maps, in which case w is None. ``validity(Y, w)`` returns named margins that are
    > 0 where the parametrisation is valid. The ``*_on_path`` hooks receive the path
    derivatives P and the path state Z as well; a system overrides them where its general
    maps are 0/0 at rest but have a limit along a path (the car's yaw).
    """

    model: PlantModel
    orders: tuple[int, ...]
    implicit: ImplicitEquation | None = None
    validity_names: tuple[str, ...] = ()
    name: str = "flat system"

    @property
    def ny(self) -> int:
        return len(self.orders)

    @property
    def k_hat(self) -> int:
        """k̂ = max k_i (Assumption 4.5)."""
        return max(self.orders)

    def state(self, Y, w):  # pragma: no cover - abstract
        raise NotImplementedError

    def input(self, Y, w):  # pragma: no cover - abstract
        raise NotImplementedError

    def validity(self, Y, w) -> dict:
        return {}

    def output(self, x) -> np.ndarray:
        """The flat output y = h(x) of the state (4.49a)."""
        return self.model.h(x)

    def state_on_path(self, P, Z, Y, w):
        return self.state(Y, w)

    def input_on_path(self, P, Z, Y, w):
        return self.input(Y, w)

    def validity_on_path(self, P, Z, Y, w) -> dict:
        return self.validity(Y, w)


class VanDeVusseFlat(FlatSystem):
    """The Van de Vusse reactor (4.62) with the flat output y = (T, (c_In - c_A)/c_B) (4.63).

    y2' = -(r_A + y2 r_B)/c_B does not depend on u, so with c_A = c_In - y2 c_B (4.64b) c_B
    solves G(c_B; T, y2, y2') = y2' c_B + r_A + y2 r_B = 0 (4.64a), a quadratic whose branch
    through the steady states is taken (the smaller c_A). Differentiating G = 0 in time gives
    c_B', and c_B' = r_B - c_B u1 gives u1, affine in y2'' (4.64d); T' from (4.62c) gives u2
    (4.64e). Hence k = (1, 2), k̂ = 2 and the timing law θ''' = v. The parametrisation is
    singular where the quadratic has a double root (G_w = 0).
    """

    orders = (1, 2)
    validity_names = ("real root of (4.64a)", "c_B > 0", "c_A > 0")
    name = "Van de Vusse (4.63)"

    def __init__(self, model: VanDeVusseModel | None = None):
        self.model = VanDeVusseModel() if model is None else model
        self.implicit = ImplicitEquation(self._residual, self._solve, "c_B")

    def _rates(self, T):
        p = self.model.params
        k1 = p.k10 * np.exp(-p.E1 / (T + p.T0))
        k2 = p.k20 * np.exp(-p.E2 / (T + p.T0))
        return k1, k2

    def _residual(self, c_B, Y):
        T, y2, y2d = Y[0][0], Y[1][0], Y[1][1]
        k1, k2 = self._rates(T)
        c_A = self.model.params.c_in - y2 * c_B
        return y2d * c_B - k1 * c_A - k2 * c_A * c_A + y2 * k1 * (c_A - c_B)

    def _quadratic(self, Y):
        """β, the discriminant of k2 c_A² - β c_A + c_In (k1 - ω) = 0, ω = y2'/y2."""
        T, y2, y2d = Y[0][0], Y[1][0], Y[1][1]
        k1, k2 = self._rates(T)
        omega = y2d / y2
        beta = k1 * y2 - omega
        c_in = self.model.params.c_in
        return k1, k2, beta, beta * beta - 4.0 * k2 * c_in * (k1 - omega), omega

    def _solve(self, Y):
        k1, k2, beta, disc, omega = self._quadratic(Y)
        c_in = self.model.params.c_in
        # Smaller root in the cancellation-free form; a negative discriminant (outside the
        # domain) is clipped so that iterates stay finite, the margin reports it.
        c_A = 2.0 * c_in * (k1 - omega) / (beta + np.sqrt(np.maximum(disc, 0.0)))
        return (c_in - c_A) / Y[1][0]

    def validity(self, Y, c_B):
        k1, _, _, disc, _ = self._quadratic(Y)
        y2 = Y[1][0]
        return {"real root of (4.64a)": disc / ((k1 * y2) * (k1 * y2)), "c_B > 0": c_B,
                "c_A > 0": self.model.params.c_in - y2 * c_B}

    def state(self, Y, c_B):
        return (self.model.params.c_in - Y[1][0] * c_B, c_B, Y[0][0])  # (4.64a-c)

    def input(self, Y, c_B):
        p = self.model.params
        T, Td = Y[0][0], Y[0][1]
        y2, y2d, y2dd = Y[1][0], Y[1][1], Y[1][2]
        k1, k2 = self._rates(T)
        k1T = k1 * p.E1 / ((T + p.T0) * (T + p.T0))
        k2T = k2 * p.E2 / ((T + p.T0) * (T + p.T0))
        c_A = p.c_in - y2 * c_B
        G_cA = -k1 - 2.0 * k2 * c_A + y2 * k1  # ∂G/∂c_A with c_B, T, y2 fixed
        G_cB = (y2d - y2 * k1) - y2 * G_cA  # total, through c_A = c_In - y2 c_B
        G_y2 = k1 * (c_A - c_B) - c_B * G_cA
        G_T = -k1T * c_A - k2T * c_A * c_A + y2 * k1T * (c_A - c_B)
        c_Bd = -(G_T * Td + G_y2 * y2d + c_B * y2dd) / G_cB  # d/dt G = 0
        u1 = (k1 * (c_A - c_B) - c_Bd) / c_B  # (4.62b)
        h = -p.delta * (k1 * (c_A * p.H_AB + c_B * p.H_BC) + k2 * c_A * c_A * p.H_AD)
        u2 = T + (Td - h - (p.T_in - T) * u1) / p.alpha  # (4.62c)
        return (u1, u2)


class CarFlat(FlatSystem):
    """The kinematic car (4.61) with the flat output y = (x1, x2) (Example 4.3).

    Φ = (y1, y2, arctan(y2'/y1')), Ψ1 = y1' sqrt(1 + (y2'/y1')²),
    Ψ2 = arctan((1 + (y2'/y1')²)^(-3/2) (y2'' y1' - y2' y1'')/y1'³), valid for a yaw in
    (-π/2, π/2), i.e. y1' > 0. Along a path the yaw is arctan(p2'/p1') and the steering angle
    depends on the geometry only, so the maps are continuous at rest (the thesis's
    substitution for p = (θ, ρ(θ))); the flat output's domain is then p1'(θ) > 0.
    """

    orders = (2, 2)
    validity_names = ("yaw in (-π/2, π/2)",)
    name = "kinematic car (4.61)"

    def __init__(self, model: CarModel | None = None):
        self.model = CarModel() if model is None else model

    def output(self, x):
        return np.asarray(x, dtype=float)[..., :2]

    def state(self, Y, w):
        return (Y[0][0], Y[1][0], np.arctan(Y[1][1] / Y[0][1]))

    def input(self, Y, w):
        y1d, y1dd, y2d, y2dd = Y[0][1], Y[0][2], Y[1][1], Y[1][2]
        s2 = y1d * y1d + y2d * y2d
        return (np.sqrt(s2), np.arctan((y1d * y2dd - y2d * y1dd) / s2**1.5))

    def validity(self, Y, w):
        return {"yaw in (-π/2, π/2)": Y[0][1]}

    def state_on_path(self, P, Z, Y, w):
        return (P[0][0], P[1][0], np.arctan(P[1][1] / P[0][1]))

    def input_on_path(self, P, Z, Y, w):
        p1d, p1dd, p2d, p2dd = P[0][1], P[0][2], P[1][1], P[1][2]
        s2 = p1d * p1d + p2d * p2d
        return (Z[1] * np.sqrt(s2), np.arctan((p1d * p2dd - p2d * p1dd) / s2**1.5))

    def validity_on_path(self, P, Z, Y, w):
        p1d, p2d = P[0][1], P[1][1]
        return {"yaw in (-π/2, π/2)": p1d / np.sqrt(p1d * p1d + p2d * p2d)}  # cos x3


class TwoLinkArmFlat(FlatSystem):
    """The robot (5.21) with the flat output y = q: Φ = (q, q'), Ψ = B(q) q'' + C(q, q') q'
    + g(q), the inverse dynamics (fully actuated, so flat everywhere)."""

    orders = (2, 2)
    name = "two-link arm (5.21)"

    def __init__(self, model: TwoLinkArmModel | None = None):
        self.model = TwoLinkArmModel() if model is None else model

    def state(self, Y, w):
        return (Y[0][0], Y[1][0], Y[0][1], Y[1][1])

    def input(self, Y, w):
        p = self.model.params
        (q1, q1d, q1dd), (q2, q2d, q2dd) = Y
        c2 = np.cos(q2)
        b11, b12 = p.b1 + p.b2 * c2, p.b3 + p.b4 * c2
        h = p.c1 * np.sin(q2)
        g12 = p.g2 * np.cos(q1 + q2)
        u1 = b11 * q1dd + b12 * q2dd + h * (2.0 * q1d * q2d + q2d * q2d) + p.g1 * np.cos(q1) + g12
        u2 = b12 * q1dd + p.b5 * q2dd - h * q1d * q1d + g12
        return (u1, u2)


# ----------------------------------------------------------------------------- projection

class ProjectedMaps(NamedTuple):
    """x = Φ(z), u = Ψ(z) (4.56) and validity margins at M points, with Jacobians with
    respect to (z_1, ..., z_n, v) (v = θ^(n); its column is zero unless v enters Ψ)."""

    x: np.ndarray
    u: np.ndarray
    margins: np.ndarray
    x_q: np.ndarray | None
    u_q: np.ndarray | None
    margins_q: np.ndarray | None
    implicit_residual: np.ndarray | None
    implicit_slope: np.ndarray | None


class PathProjection:
    """The flat system along a path: (4.55)/(4.56) on the chain z = (θ, ..., θ^(n-1)).

    ``chain_length`` n is k̂ + 1 by default (Assumption 4.5: θ^(k̂+1) = v, u continuous); with
    n = k̂ the last derivative θ^(k̂) = v enters Ψ directly (piecewise constant v, a jumping
    u, as for the robot and the car in Example 4.3). ``components`` selects the flat output's
    coordinates among the path's (the car's path (5.14) also lists the yaw).

    Raises `PathValidityError` where the path at rest leaves the flat parametrisation's
    domain of validity or the implicit equation is singular (checked on ``check_num``
    points).
    """

    def __init__(self, flat: FlatSystem, path, chain_length: int | None = None,
                 components=None, check_num: int = 1001):
        if not isinstance(flat, FlatSystem):
            raise TypeError(f"flat must be a FlatSystem, got {type(flat).__name__}")
        self.flat, self.path = flat, path
        k = flat.k_hat
        n = k + 1 if chain_length is None else int(chain_length)
        if n not in (k, k + 1) or n < 1:
            raise ValueError(f"chain_length must be k̂ = {k} or k̂ + 1 = {k + 1}, got {n}")
        self.n = n
        comps = tuple(range(path.dim)) if components is None else tuple(int(c) for c in components)
        if len(comps) != flat.ny or not all(0 <= c < path.dim for c in comps):
            raise ValueError(f"the flat output has {flat.ny} components; choose them among the "
                             f"path's {path.dim} (components = {components})")
        self.components = comps
        self.domain = path.domain
        self.nx, self.nu = flat.model.nx, flat.model.nu
        self.margin_names = tuple(flat.validity_names)
        self.check_path(check_num)

    @property
    def k_hat(self) -> int:
        return self.flat.k_hat

    @property
    def v_enters_input(self) -> bool:
        return self.n == self.flat.k_hat

    def rest(self, theta) -> np.ndarray:
        """z = (θ, 0, ..., 0), the steady states along the path."""
        theta = np.atleast_1d(np.asarray(theta, dtype=float))
        z = np.zeros((theta.size, self.n))
        z[:, 0] = theta
        return z

    def evaluate(self, z, v=None, derivatives: bool = True) -> ProjectedMaps:
        """Φ(z), Ψ(z) (and margins) at the rows of z (M, n), with v (M,) if it enters Ψ;
        with ``derivatives`` also their Jacobians with respect to (z, v)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        if z.shape[-1] != self.n:
            raise ValueError(f"z must have shape (M, {self.n}), got {z.shape}")
        M, n = z.shape[0], self.n
        v = np.zeros(M) if v is None else np.broadcast_to(np.asarray(v, dtype=float), (M,))
        if derivatives:
            q = _seed_jets(np.column_stack([z, v]), np.eye(n + 1))
            Z, vj = q[:n], q[n]
        else:
            Z, vj = [z[:, j] for j in range(n)], v
        comps, res, slope = self.evaluate_jets(Z, vj)
        K = 1 if derivatives else 0
        parts = [np.stack([_coefficients(c, K, n + 1, M) for c in group], axis=-1)
                 if group else np.zeros((K + 1, n + 1, M, 0)) for group in comps]
        values = [p[0, 0] for p in parts]
        grads = [np.moveaxis(p[1], 0, -1) if derivatives else None for p in parts]
        return ProjectedMaps(*values, *grads, res, slope)

    def evaluate_jets(self, Z, v=None):
        """Φ, Ψ and the margins as Taylor series (jets) in the variables of Z and v.

        Z[j] = θ^(j), j < n, and v = θ^(n): jets of one order K and shape (D, M) or arrays
        (M,). The path enters as p^(r)(θ(ε)) by Taylor composition with p^(r+j), j <= K; θ is
        expanded about its value clipped to the path's domain. Returns ((x components,
        u components, margin components), implicit residual, ∂G/∂w or None).
        """
        k, n = self.k_hat, self.n
        K = max((a.order for a in list(Z) + [v] if isinstance(a, Jet)), default=0)
        theta = np.clip(_value(Z[0]), *self.domain)
        d = self.path.derivatives(theta, k + K)[..., self.components]  # (k+K+1, M, ny)
        delta = Z[0] - theta if isinstance(Z[0], Jet) else 0.0
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            P = [[_taylor_compose(d[r:, :, i], delta, K) for r in range(k + 1)]
                 for i in range(self.flat.ny)]
            Zf = list(Z) + ([0.0 if v is None else v] if n == k else [])
            Y = output_derivatives(P, Zf, k)
            w, res, slope = self._implicit(Y, K)
            xs = self.flat.state_on_path(P, Zf, Y, w)
            us = self.flat.input_on_path(P, Zf, Y, w)
            margins = self.flat.validity_on_path(P, Zf, Y, w)
        return (list(xs), list(us), [margins[name] for name in self.margin_names]), res, slope

    def _implicit(self, Y, K: int):
        """w of the implicit equation as a jet: G(w(ε), Y(ε)) = 0 order by order, each
        order linear in its coefficient with slope ∂G/∂w (implicit-function theorem)."""
        eq = self.flat.implicit
        if eq is None:
            return None, None, None
        Yv = [[_value(a) for a in row] for row in Y]
        w = np.asarray(eq.solve(Yv), dtype=float)
        G_w = eq.residual(Jet(np.stack([w, np.ones_like(w)])), Yv).c[1]
        G0 = np.asarray(_value(eq.residual(w, Yv)), dtype=float)
        if K == 0:
            return w, G0, G_w
        shape = next(a.c.shape[1:] for row in Y for a in row if isinstance(a, Jet))
        c = np.zeros((K + 1, *shape))
        c[0] = w
        for order in range(1, K + 1):
            G = eq.residual(Jet(c.copy()), Y)
            c[order] = -G.c[order] / G_w
        return Jet(c), G0, G_w

    def check_path(self, num: int = 1001):
        """Raise `PathValidityError` at the first θ where the path at rest is invalid."""
        theta = np.linspace(*self.domain, int(num))
        maps = self.evaluate(self.rest(theta), derivatives=False)
        name = getattr(self.path, "name", "") or "path"
        where = f"path {name!r} at rest, flat system {self.flat.name}"
        bad = ~(np.isfinite(maps.x).all(1) & np.isfinite(maps.u).all(1))
        for j, mname in enumerate(self.margin_names):
            col = maps.margins[:, j]
            b = ~(col > 0)
            if b.any():
                i = int(np.flatnonzero(b)[0])
                raise PathValidityError(
                    f"{where}: the flat output leaves the domain of validity ({mname}) at "
                    f"θ = {theta[i]:.6g} (margin {col[i]:.3g}); valid on "
                    f"[{self.domain[0]:.6g}, {theta[max(i - 1, 0)]:.6g}] only"
                    if i else f"{where}: the flat output is outside the domain of validity "
                    f"({mname}) at the path start θ = {theta[0]:.6g} (margin {col[0]:.3g})",
                    theta[i], mname)
        if maps.implicit_slope is not None:
            scale = np.max(np.abs(maps.implicit_slope))
            sing = np.abs(maps.implicit_slope) <= 1e-9 * max(scale, 1e-300)
            if sing.any():
                i = int(np.flatnonzero(sing)[0])
                raise PathValidityError(
                    f"{where}: singular parametrisation, ∂G/∂{self.flat.implicit.name} = 0 in "
                    f"(4.64a) at θ = {theta[i]:.6g}", theta[i], "singular implicit equation")
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise PathValidityError(f"{where}: Φ or Ψ is not finite at θ = {theta[i]:.6g}",
                                    theta[i], "not finite")


# ----------------------------------------------------------------------------- Definition 4.4

@dataclass(frozen=True)
class ConsistencyViolation:
    """A stretch [theta_start, theta_end] of the path where a constraint's margin at the
    steady state is <= tol (strong consistency fails) or < 0 (weak fails too)."""

    constraint: str
    theta_start: float
    theta_end: float
    worst_theta: float
    worst_margin: float
    weak: bool
    """True if the steady state leaves the closed set there (weak consistency fails)."""


@dataclass
class SteadyStateConsistency:
    """The result of `steady_state_consistency` (Definition 4.4).

    ``margins[name]`` are the distances of x_s(θ), u_s(θ) to each constraint on the grid
    ``theta``; ``equilibrium_residual`` is max |f(x_s, u_s)| (4.58a), ``output_residual``
    max |h(x_s) - p(θ)| (4.58b).
    """

    weak: bool
    strong: bool
    theta: np.ndarray
    x: np.ndarray
    u: np.ndarray
    margins: dict
    violations: list
    equilibrium_residual: float
    output_residual: float

    def summary(self) -> str:
        kind = "strongly" if self.strong else ("weakly" if self.weak else "not")
        lines = [f"path is {kind} steady-state consistent (Definition 4.4)"]
        for v in self.violations:
            what = "leaves the closed set" if v.weak else "touches the boundary"
            lines.append(f"  {v.constraint}: steady state {what} on θ ∈ [{v.theta_start:.6g}, "
                         f"{v.theta_end:.6g}], worst margin {v.worst_margin:.3g} at θ = "
                         f"{v.worst_theta:.6g}")
        return "\n".join(lines)


def _bound_rows(bounds: Box, names, kind: str):
    """(name, index, sign, bound) of the finite bounds: margin = sign (w_index - bound)."""
    rows = []
    for i, (lo, up) in enumerate(zip(bounds.lower, bounds.upper)):
        if np.isfinite(lo):
            rows.append((f"{names[i]} >= {lo:g}", kind, i, 1.0, lo))
        if np.isfinite(up):
            rows.append((f"{names[i]} <= {up:g}", kind, i, -1.0, up))
    return rows


def _crossing(theta, margin, i, j):
    """θ where the margin crosses 0 between grid points i and j (linear interpolation)."""
    a, b = margin[i], margin[j]
    if not (np.isfinite(a) and np.isfinite(b)) or a == b:
        return float(theta[j])
    return float(theta[i] + (theta[j] - theta[i]) * a / (a - b))


def steady_state_consistency(projection: PathProjection, state_bounds: Box | None = None,
                             input_bounds: Box | None = None, num: int = 2001,
                             tol: float = 1e-9) -> SteadyStateConsistency:
    """Check Definition 4.4 numerically on ``num`` points of the path.

    The steady state with output p(θ) is (x_s, u_s) = (Φ(θ, 0, ...), Ψ(θ, 0, ...)); weak
    consistency asks (x_s, u_s) ∈ X × U for all θ (closed sets; the thesis's text repeats
    "int" for both notions, but "if additionally ... int" makes the weak one the closed
    one), strong consistency asks the interior (margin > tol, relative to the bound's scale).
    Where the flat output is invalid the margins of the domain count like constraints.
    """
    model = projection.flat.model
    X = model.state_bounds if state_bounds is None else state_bounds
    U = model.input_bounds if input_bounds is None else input_bounds
    theta = np.linspace(*projection.domain, int(num))
    maps = projection.evaluate(projection.rest(theta), derivatives=False)
    margins = {}
    for name, kind, i, sign, b in (_bound_rows(X, model.state_names, "x")
                                   + _bound_rows(U, model.input_names, "u")):
        w = maps.x[:, i] if kind == "x" else maps.u[:, i]
        margins[name] = sign * (w - b) / max(1.0, abs(b))
    for j, name in enumerate(projection.margin_names):
        margins[f"domain: {name}"] = maps.margins[:, j]
    violations = []
    for name, mg in margins.items():
        mg = np.where(np.isfinite(mg), mg, -np.inf)
        low = mg <= tol
        if not low.any():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, low.astype(int), 0]))
        for a, b in zip(edges[::2], edges[1::2] - 1):
            seg = slice(a, b + 1)
            k = a + int(np.argmin(mg[seg]))
            start = theta[a] if a == 0 else _crossing(theta, mg - tol, a - 1, a)
            end = theta[b] if b == len(theta) - 1 else _crossing(theta, mg - tol, b, b + 1)
            violations.append(ConsistencyViolation(name, start, end, float(theta[k]),
                                                   float(mg[k]), bool(mg[k] < 0)))
    ok = np.isfinite(maps.x).all() and np.isfinite(maps.u).all()
    with np.errstate(invalid="ignore"):
        f = model.f(maps.x, maps.u) if ok else np.full_like(maps.x, np.nan)
        y = projection.flat.output(maps.x) if ok else np.nan
    p = projection.path(theta)[:, projection.components]
    weak = ok and not any(v.weak for v in violations)
    return SteadyStateConsistency(
        weak=bool(weak), strong=bool(weak and not violations), theta=theta, x=maps.x, u=maps.u,
        margins=margins, violations=violations,
        equilibrium_residual=float(np.max(np.abs(f))),
        output_residual=float(np.max(np.abs(y - p))))


@dataclass(frozen=True)
class InputScaling:
    """|Ψ_i(θ, z2, 0, ...)| as z2 ↓ 0 (4.60): ``norms`` (len(speeds), len(theta), nu)."""

    theta: np.ndarray
    speeds: np.ndarray
    norms: np.ndarray
    satisfied: tuple[bool, ...]
    """Per input: max_θ |Ψ_i| at the smallest speed <= atol."""

    @property
    def holds(self) -> bool:
        """(4.60) for the whole input vector."""
        return all(self.satisfied)


def input_scaling(projection: PathProjection, theta=None, speeds=None,
                  atol: float = 1e-6) -> InputScaling:
    """Evaluate the input scaling property (4.60) of Corollary 4.1 along the path."""
    theta = np.linspace(*projection.domain, 201) if theta is None else np.atleast_1d(theta)
    speeds = np.logspace(0, -9, 10) if speeds is None else np.atleast_1d(speeds)
    norms = np.empty((speeds.size, theta.size, projection.nu))
    for j, s in enumerate(speeds):
        z = projection.rest(theta)
        if projection.n > 1:
            z[:, 1] = s
        norms[j] = np.abs(projection.evaluate(z, derivatives=False).u)
    smallest = int(np.argmin(speeds))
    return InputScaling(theta, speeds, norms,
                        tuple(bool(norms[smallest, :, i].max() <= atol)
                              for i in range(projection.nu)))


# ----------------------------------------------------------------------------- OCP (4.57)

def chain_flow(z, v, t):
    """Exact flow of the chain z' = A z + B v (4.57b) for time t with v constant.

    z (M, n), v (M,), t (M,) -> z(t) (M, n), ∂z(t)/∂z (M, n, n), ∂z(t)/∂v (M, n),
    ∂z(t)/∂t (M, n): z_i(t) = Σ_{j>=i} z_j t^(j-i)/(j-i)! + v t^(n-i)/(n-i)!.
    """
    z = np.atleast_2d(z)
    M, n = z.shape
    t = np.broadcast_to(np.asarray(t, dtype=float), (M,))
    powers = np.stack([t**k / math.factorial(k) for k in range(n + 1)], axis=1)  # (M, n+1)
    zv = np.column_stack([z, v])
    i, j = np.meshgrid(np.arange(n), np.arange(n + 1), indexing="ij")
    T = np.where(j >= i, powers[:, np.clip(j - i, 0, n)], 0.0)  # (M, n, n+1)
    zt = np.einsum("mij,mj->mi", T, zv)
    dzt = np.column_stack([zt[:, 1:], v])  # z'(t)
    return zt, T[:, :, :n], T[:, :, n], dzt


class _NormalisedChain:
    """The chain (4.57b) in normalised variables over unit intervals (τ = t/h, h = T/N):
    ζ_j = θ^(j) h^j, ν = v h^n, so dζ/dτ = A ζ + B ν for every h. The interval length h is a
    state moved by w in a first set-up interval only (x_0 = (ζ0, h_guess) can stay fixed
    while h is free). X = (ζ, h), U = (ν, w); linear, so RK4 is its exact flow."""

    def __init__(self, n: int):
        self.n = n
        self.nx, self.nu = n + 1, 2
        A = np.zeros((n + 1, n + 1))
        A[np.arange(n - 1), np.arange(1, n)] = 1.0
        B = np.zeros((n + 1, 2))
        B[n - 1, 0] = B[n, 1] = 1.0
        self._A, self._B = A, B

    def f(self, x, u):
        return np.asarray(x, float) @ self._A.T + np.asarray(u, float) @ self._B.T

    def jacobians(self, x, u):
        lead = np.asarray(x).shape[:-1]
        return (np.broadcast_to(self._A, lead + self._A.shape),
                np.broadcast_to(self._B, lead + self._B.shape))


def _smoothstep(n: int) -> np.polynomial.Polynomial:
    """s(τ) on [0, 1] with s(0) = 0, s(1) = 1 and s^(j)(0) = s^(j)(1) = 0 for j = 1..n-1."""
    P = np.polynomial.Polynomial
    tau = P([0.0, 1.0])
    return tau**n * sum(math.comb(n - 1 + k, k) * (1 - tau) ** k for k in range(n))


@dataclass
class FeedforwardSolution:
    """A solution of (4.57): the end time, v on the grid and z at its nodes, exact between."""

    problem: MinimumTimeFeedforward
    duration: float
    """The transition time T [time unit of the model]."""
    z_nodes: np.ndarray
    """z at t_k = k T / N, shape (N+1, n)."""
    v: np.ndarray
    """Piecewise constant virtual input on the N intervals."""
    ocp: OCPSolution
    initial_duration: float
    """T of the admissible slow motion the SQP started from (Theorem 4.3's construction)."""
    stages: list = field(default_factory=list)
    """Per SQP run (continuation, then refinement): weight, iterations, status, duration."""

    @property
    def iterations(self) -> int:
        """SQP iterations over all stages."""
        return int(sum(s["iterations"] for s in self.stages))

    @property
    def times(self) -> np.ndarray:
        return np.linspace(0.0, self.duration, self.v.size + 1)

    def path_state(self, t):
        """(z(t) (M, n), v(t) (M,)) from the exact flow of the chain."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        N = self.v.size
        h = self.duration / N
        k = np.clip(np.floor(t / h).astype(int), 0, N - 1)
        return chain_flow(self.z_nodes[k], self.v[k], t - k * h)[0], self.v[k]

    def evaluate(self, t):
        """(z(t), v(t), x(t) = Φ(z(t)), u(t) = Ψ(z(t))) (4.56)."""
        z, v = self.path_state(t)
        maps = self.problem.projection.evaluate(z, v, derivatives=False)
        return z, v, maps.x, maps.u

    def fine_times(self, per_interval: int = 50) -> np.ndarray:
        """A grid with ``per_interval`` steps in each interval, the nodes included."""
        N = self.v.size
        s = np.linspace(0.0, 1.0, int(per_interval) + 1)
        return np.unique((np.arange(N)[:, None] + s[None, :]).reshape(-1) * self.duration / N)

    def check(self, per_interval: int = 50) -> dict:
        """Constraint violations on a fine grid between the OCP's nodes (absolute units)."""
        pb = self.problem
        z, v = self.path_state(self.fine_times(per_interval))
        maps = pb.projection.evaluate(z, v, derivatives=False)
        return {
            "max_input_violation": float(np.max(pb.input_bounds.violation(maps.u))),
            "max_state_violation": float(np.max(pb.state_bounds.violation(maps.x))),
            "min_domain_margin": float(np.min(maps.margins, initial=np.inf)),
            "min_path_speed": float(np.min(z[:, 1])) if pb.n > 1 else float(np.min(v)),
            "max_virtual_input_violation": float(np.max(pb.v_bounds.violation(v[:, None]))),
            "end_state_error": float(np.max(np.abs(self.z_nodes[-1] - pb.end_state)
                                            / pb.z_scale)),
            "theta_range": (float(z[:, 0].min()), float(z[:, 0].max())),
        }

    def input_trajectory(self, per_interval: int = 50):
        """u(t) = Ψ(z(t)) sampled on the fine grid, as a first-order-hold PiecewisePolynomial.

        Where u jumps (v enters Ψ, chain_length = k̂) the hold ramps over one sample."""
        from pydrake.trajectories import PiecewisePolynomial

        t = self.fine_times(per_interval)
        return PiecewisePolynomial.FirstOrderHold(t, self.evaluate(t)[3].T)


class MinimumTimeFeedforward:
    """The minimum-time OCP (4.57) (F = 0) along a path, on the SQP core (Clarabel QPs).

    Discretisation: v piecewise constant on N intervals of length h = T/N. In the normalised
    variables ζ_j = θ^(j) h^j, ν = v h^n the chain (4.57b) is the unit-step integrator chain
    for every h (`_NormalisedChain`, linear, RK4 exact), so the free end time T = N h enters
    only the node constraints. Constraints: z(0) = (θ0, 0, ...), z(T) = (θ1, 0, ...)
    (4.57c,d; `TerminalEquality`); θ ∈ [θ0, θ1] and z2 >= 0 (4.57e), linear in ζ; u = Ψ(z)
    ∈ U (4.57f), x = Φ(z) ∈ X (4.57g), the domain margins >= ``margin`` and v = ν/h^n ∈ V
    (4.57h) as one `NodeConstraint` at the fractions ``constraint_points`` of every interval
    (exact intermediate z from the chain's flow). Every row is scaled to O(1), and rows that
    other constraints already fix (at the rest points, and at σ = 1 where they repeat σ = 0 of
    the next interval) are left out: active duplicates make the QP multipliers degenerate.
    Cost T/T0 + ``regularization`` Σ (v/max|V|)²: minimum time with a Gauss–Newton term that
    gives the QPs curvature in v; it is lowered along ``continuation`` (each solve
    warm-started from the last) to its final value, whose share of the cost is below N times
    that value (see `FeedforwardSolution.stages`). Jacobians are exact: jets through Φ and Ψ, the
    implicit-function theorem, the chain's flow; no finite differences.

    The SQP starts from the admissible slow motion of Theorem 4.3's proof: θ(t) = θ0 + Δθ
    s(t/T0) with a smoothstep s, T0 found by doubling and bisection until every constraint
    holds on a fine grid. Raises `PathConsistencyError` if the path is not steady-state
    consistent as ``require_consistency`` asks: "strong" (Theorem 4.3's premise, default),
    "weak" (the car, whose u1 = 0 at rest lies on the bound of U) or "none".
    """

    def __init__(self, projection: PathProjection, v_bounds, intervals: int = 60,
                 input_bounds: Box | None = None, state_bounds: Box | None = None,
                 constraint_points=(0.0, 0.5, 1.0), regularization: float = 1e-6,
                 continuation=(1e-1, 1e-2, 1e-3, 1e-4), margin: float = 1e-6,
                 options: SQPOptions | None = None, require_consistency: str = "strong",
                 consistency_num: int = 2001):
        if not isinstance(projection, PathProjection):
            raise TypeError(f"projection must be a PathProjection, got {type(projection).__name__}")
        model = projection.flat.model
        self.projection, self.n, self.N = projection, projection.n, int(intervals)
        if self.N < 2:
            raise ValueError(f"intervals must be >= 2, got {intervals}")
        if self.n < 2:
            raise ValueError("the chain needs z2 = θ' (chain_length >= 2) for (4.57e)")
        if not isinstance(v_bounds, Box):
            v_bounds = Box(*np.reshape(np.asarray(v_bounds, dtype=float), (2, 1)))
        if v_bounds.size != 1 or not np.all(np.isfinite(np.r_[v_bounds.lower, v_bounds.upper])) \
                or not v_bounds.lower[0] < 0 < v_bounds.upper[0]:
            raise ValueError(f"V must be a finite interval with 0 inside, got {v_bounds}")
        self.v_bounds = v_bounds
        self.input_bounds = model.input_bounds if input_bounds is None else input_bounds
        self.state_bounds = model.state_bounds if state_bounds is None else state_bounds
        pts = np.asarray(constraint_points, dtype=float)
        if pts.ndim != 1 or pts.size < 1 or np.any((pts < 0) | (pts > 1)):
            raise ValueError(f"constraint_points must be fractions in [0, 1], got {pts}")
        weights = [float(w) for w in continuation] + [float(regularization)]
        if not all(w >= 0 for w in weights):
            raise ValueError(f"regularization weights must be >= 0, got {weights}")
        self.constraint_points, self.regularization = pts, weights[-1]
        self.continuation = tuple(w for w in weights[:-1] if w > weights[-1])
        self.margin = float(margin)
        self.consistency = steady_state_consistency(projection, self.state_bounds,
                                                    self.input_bounds, consistency_num)
        if require_consistency not in ("strong", "weak", "none"):
            raise ValueError(f"require_consistency must be 'strong', 'weak' or 'none', "
                             f"got {require_consistency!r}")
        if (require_consistency == "strong" and not self.consistency.strong) or (
                require_consistency == "weak" and not self.consistency.weak):
            raise PathConsistencyError(self.consistency.summary(), self.consistency)
        theta0, theta1 = projection.domain
        self.start_state = projection.rest(theta0)[0]
        self.end_state = projection.rest(theta1)[0]
        self._rows = self._constraint_rows()
        # Gauss–Newton Hessian: the chain is linear, and the node constraints' curvature
        # (central differences of their Jacobians in the core's "exact" mode) leaves the
        # iterates unchanged here at twice the cost.
        self.options = options or SQPOptions(max_iterations=100, hessian="gauss_newton")
        self.initial_duration = self._admissible_duration()
        self._build(self.initial_duration)

    # ---------------------------------------------------------------- constraint rows
    def _constraint_rows(self):
        """(kind, index, lower, upper, scale) of every constrained quantity (kind u, x, m)."""
        ss = self.consistency
        rows = []
        for kind, box, values in (("u", self.input_bounds, ss.u), ("x", self.state_bounds, ss.x)):
            for i in range(box.size):
                lo, up = box.lower[i], box.upper[i]
                if not (np.isfinite(lo) or np.isfinite(up)):
                    continue
                width = up - lo if np.isfinite(lo) and np.isfinite(up) else np.ptp(values[:, i])
                rows.append((kind, i, lo, up, max(width, 1e-3 * np.max(np.abs(values[:, i])),
                                                  1e-9)))
        for j in range(len(self.projection.margin_names)):
            rows.append(("m", j, self.margin, np.inf, 1.0))
        return rows

    def _depends_on_v(self) -> np.ndarray:
        """Which rows depend on v = θ^(n) directly (structurally: jets give exact zeros)."""
        rng = np.random.default_rng(0)
        theta = np.linspace(*self.projection.domain, 7)
        z = self.projection.rest(theta)
        z[:, 1:] = rng.uniform(0.0, 1e-3, z[:, 1:].shape) * self.z_scale[1:]
        maps = self.projection.evaluate(z, rng.uniform(-1e-3, 1e-3, theta.size) * self._v_unit)
        return np.any(self._rows_of(maps, True)[1][:, :, self.n] != 0.0, axis=0)

    def _rows_of(self, maps: ProjectedMaps, derivatives: bool):
        src = {"u": (maps.u, maps.u_q), "x": (maps.x, maps.x_q),
               "m": (maps.margins, maps.margins_q)}
        M = maps.x.shape[0]
        val = np.column_stack([src[k][0][:, i] / s for k, i, _, _, s in self._rows]
                              + [np.zeros((M, 0))])
        if not derivatives:
            return val, None
        jac = [src[k][1][:, i][:, None] / s for k, i, _, _, s in self._rows]
        return val, np.concatenate(jac + [np.zeros((M, 0, self.n + 1))], axis=1)

    def _bounds(self):
        lo = [r[2] / r[4] for r in self._rows] + [self.v_bounds.lower[0] / self._v_unit]
        up = [r[3] / r[4] for r in self._rows] + [self.v_bounds.upper[0] / self._v_unit]
        return np.array(lo), np.array(up)

    def _constraint_jets(self, X, U, directions, order: int):
        """The scaled rows (u, x, margins at each σ; then v/|V|) as jets in (ζ, h, ν)."""
        n, sig = self.n, self.constraint_points
        S, M = sig.size, X.shape[0]
        q = _seed_jets(np.repeat(np.column_stack([X[:, :n + 1], U[:, 0]]), S, 0), directions,
                      order)
        zeta, h, nu = q[:n], q[n], q[n + 1]
        s = np.tile(sig, M)
        fac = [s**k / math.factorial(k) for k in range(n + 1)]
        z = []
        for i in range(n):  # exact unit-step flow of the normalised chain, then z_i = ζ_i/h^i
            zs = nu * fac[n - i]
            for j in range(i, n):
                zs = zs + zeta[j] * fac[j - i]
            z.append(zs if i == 0 else zs * h ** (-i))
        v = nu * h ** (-n)
        (xs, us, ms), _, _ = self.projection.evaluate_jets(z, v)
        src = {"u": us, "x": xs, "m": ms}
        rows = [src[kind][i] / scale for kind, i, _, _, scale in self._rows]
        return rows, v / self._v_unit

    def _node_constraint(self) -> NodeConstraint:
        """u, x, margins at the fractions σ of every motion interval and v ∈ V (4.57f-h)."""
        n, S, R = self.n, self.constraint_points.size, len(self._rows)
        m = n + 2  # variables (ζ, h, ν) of a node

        lo, up = self._bounds()
        safe = np.where(np.isfinite(lo[:-1]) & np.isfinite(up[:-1]), 0.5 * (lo[:-1] + up[:-1]),
                        np.where(np.isfinite(lo[:-1]), lo[:-1] + 1.0, up[:-1] - 1.0))
        # Rows that do not depend on ν are fixed at the start (x_0, ν_0 = 0) and, at σ = 1,
        # equal those at σ = 0 of the next interval (or the end condition): masked there, since
        # active duplicates make the QP's multipliers degenerate.
        first = np.flatnonzero(self.constraint_points == 0.0)
        last = np.flatnonzero(self.constraint_points == 1.0)
        fixed = ~self._depends_on_v()

        def fun(X, U):
            M = X.shape[0]
            rows, vrow = self._constraint_jets(X, U, np.eye(m), 1)
            C = np.stack([_coefficients(r, 1, m, M * S) for r in rows] +
                         [_coefficients(vrow, 1, m, M * S)], axis=-1)  # (2, m, M S, R+1)
            c = C[0, 0].reshape(M, S, R + 1)
            G = np.moveaxis(C[1], 0, -1).reshape(M, S, R + 1, m)
            mask = np.zeros((M, S, R), dtype=bool)
            mask[:, last] = fixed
            if M == self.N:
                mask[0, first] = fixed
            c[:, :, :R] = np.where(mask, safe, c[:, :, :R])
            G[:, :, :R] = np.where(mask[..., None], 0.0, G[:, :, :R])
            c = np.concatenate([c[:, :, :R].reshape(M, S * R), c[:, 0, R:]], 1)
            G = np.concatenate([G[:, :, :R].reshape(M, S * R, m), G[:, 0, R:]], 1)
            cu = np.concatenate([G[:, :, n + 1:], np.zeros(G.shape[:2] + (1,))], 2)
            return c, G[:, :, :n + 1], cu

        return NodeConstraint(fun, np.r_[np.tile(lo[:-1], S), lo[-1]],
                              np.r_[np.tile(up[:-1], S), up[-1]],
                              nodes=tuple(range(1, self.N + 1)))

    def _progress_constraints(self) -> list:
        """θ ∈ [θ0, θ1] and z2 >= 0 (4.57e): linear in ζ (z2 = ζ2/h, h > 0). Not at the rest
        nodes 1 and N+1, where x_0, ν_0 = 0 and the end condition imply them (active bounds
        implied by other constraints make the QP's multipliers degenerate)."""
        n, N = self.n, self.N
        theta0, theta1 = self.projection.domain
        rows = min(n, 2)
        lo, up = np.r_[theta0, 0.0][:rows], np.r_[theta1, np.inf][:rows]
        scale = np.r_[self._zeta_scale[:rows]]

        def at(sigma):
            def fun(X, U):
                M = X.shape[0]
                zs, dz, dnu, _ = chain_flow(X[:, :n], U[:, 0], np.full(M, sigma))
                cx = np.concatenate([dz[:, :rows], np.zeros((M, rows, 1))], 2) / scale[:, None]
                cu = np.stack([dnu[:, :rows], np.zeros((M, rows))], 2) / scale[:, None]
                return zs[:, :rows] / scale, cx, cu
            return fun

        out = [NodeConstraint(at(0.0), lo / scale, up / scale, nodes=tuple(range(2, N + 1)))]
        if n > 1:  # z2 = ζ2/h at rest at both ends; θ(t) between the nodes
            out += [NodeConstraint(at(float(s)), lo / scale, up / scale,
                                   nodes=tuple(range(1, N + 1)))
                    for s in self.constraint_points if 0.0 < s < 1.0]
        return out

    # ---------------------------------------------------------------- initial guess
    def _profile(self, T: float, t):
        """θ(t) = θ0 + Δθ s(t/T) and its derivatives up to order n (Theorem 4.3, step 2)."""
        theta0, theta1 = self.projection.domain
        s = _smoothstep(self.n)
        tau = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)
        out = [theta0 + (theta1 - theta0) * s(tau)]
        for j in range(1, self.n + 1):
            s = s.deriv()
            out.append((theta1 - theta0) * s(tau) / T**j)
        return np.column_stack(out)

    def _admissible(self, T: float, num: int = 2001) -> bool:
        zz = self._profile(T, np.linspace(0.0, T, num))
        v = zz[:, self.n]
        if np.any(self.v_bounds.violation(v[:, None]) > 0):
            return False
        c = self._rows_of(self.projection.evaluate(zz[:, :self.n], v, derivatives=False),
                          False)[0]
        lo = np.array([r[2] / r[4] for r in self._rows])
        up = np.array([r[3] / r[4] for r in self._rows])
        return bool(np.all(np.isfinite(c)) and np.all((c >= lo) & (c <= up)))

    def _admissible_duration(self) -> float:
        theta0, theta1 = self.projection.domain
        peak = np.max(np.abs(_smoothstep(self.n).deriv(self.n)(np.linspace(0, 1, 201))))
        vmax = min(-self.v_bounds.lower[0], self.v_bounds.upper[0])
        T = (peak * (theta1 - theta0) / vmax) ** (1.0 / self.n)
        for _ in range(60):
            if self._admissible(T):
                break
            T *= 2.0
        else:
            raise ValueError("no admissible slow motion along the path was found "
                             "(Theorem 4.3's construction failed); check the bounds")
        lo, hi = T / 2.0, T
        for _ in range(6):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self._admissible(mid) else (mid, hi)
        return hi

    # ---------------------------------------------------------------- OCP
    def _build(self, T_ref: float):
        n, N = self.n, self.N
        theta0, theta1 = self.projection.domain
        zz = self._profile(T_ref, np.linspace(0.0, T_ref, 401))
        peaks = np.maximum(np.max(np.abs(zz), axis=0), 1e-12 * (1 + np.abs(zz).max()))
        peaks[0] = max(theta1 - theta0, 1e-12 * abs(theta1))
        h_ref = T_ref / N
        self.z_scale = peaks[:n]
        self._v_unit = max(-self.v_bounds.lower[0], self.v_bounds.upper[0])
        zeta_scale = peaks[:n] * h_ref ** np.arange(n)
        self._zeta_scale = zeta_scale
        self.T_ref = T_ref

        nu_bound = self._v_unit * h_ref**n  # ν at |v| = max |V|: scale of ν and of its cost

        def residual(x, u, p):
            M = x.shape[0]
            ru = np.zeros((M, 1, 2))
            ru[:, 0, 0] = 1.0 / nu_bound
            return u[:, :1] / nu_bound, np.zeros((M, 1, n + 1)), ru

        def terminal_cost(x):  # T / T0 = N h / T0
            g = np.zeros(n + 1)
            g[n] = N / T_ref
            return N * x[n] / T_ref, g, np.zeros((n + 1, n + 1))

        def end_condition(x):  # (4.57d): ζ_N = (θ1, 0, ..., 0), scaled
            G = np.zeros((n, n + 1))
            G[:, :n] = np.diag(1.0 / zeta_scale)
            return (x[:n] - self.end_state) / zeta_scale, G

        lower = np.r_[np.full(n, -np.inf), 1e-4 * h_ref]
        upper = np.r_[np.full(n, np.inf), 1e4 * h_ref]

        def fixed(j, scale):  # u_j / scale = 0, a well-scaled row
            row = np.zeros((1, 1, 2))
            row[0, 0, j] = 1.0 / scale
            return lambda x, u: (u[:, j:j + 1] / scale, np.zeros((len(x), 1, n + 1)),
                                 np.broadcast_to(row, (len(x), 1, 2)))

        setup = NodeConstraint(fixed(0, nu_bound), [0.0], [0.0], nodes=(0,))  # rest: ν_0 = 0
        frozen = NodeConstraint(fixed(1, h_ref), [0.0], [0.0], nodes=tuple(range(1, N + 1)))
        self.ocp = OCP(
            dynamics=_NormalisedChain(n), horizon=float(N + 1), intervals=N + 1,
            stage_cost=ResidualCost(residual, 1, [self.regularization]),
            input_bounds=Box.unbounded(2), state_bounds=Box(lower, upper),
            soft_state_bounds=False, terminal_cost=TerminalCost(terminal_cost),
            constraints=[setup, frozen, self._node_constraint()] + self._progress_constraints(),
            terminal_sets=[TerminalEquality(end_condition, n)],
            state_scale=np.r_[zeta_scale, h_ref], input_scale=np.array([nu_bound, h_ref]))
        self.solver = SQPSolver(self.ocp, self.options)

    def _normalise(self, z, v, h):
        """(ζ, ν) of (z, v) for the interval length h."""
        return z * h ** np.arange(self.n), v * h**self.n

    def initial_guess(self, T: float | None = None):
        """(x0, X (N+2, n+1), U (N+1, 2)) of the slow admissible motion of duration T."""
        T = self.initial_duration if T is None else float(T)
        n, N = self.n, self.N
        h = T / N
        zz = self._profile(T, np.linspace(0.0, T, N + 1))
        X = np.zeros((N + 2, n + 1))
        X[0, :n] = self.start_state
        X[1:, :n], _ = self._normalise(zz[:, :n], 0.0, h)
        X[:, n] = h
        U = np.zeros((N + 1, 2))
        U[1:, 0] = np.diff(X[1:, n - 1])  # interval means of θ^(n), normalised
        return X[0].copy(), X, U

    def row_violations(self, solution: FeedforwardSolution, per_interval: int = 50):
        """Largest violation of each constrained row (scaled) on a fine grid of ``solution``."""
        z, v = solution.path_state(solution.fine_times(per_interval))
        c = self._rows_of(self.projection.evaluate(z, v, derivatives=False), False)[0]
        lo, up = self._bounds()
        return np.max(np.maximum(np.maximum(lo[:-1] - c, c - up[:-1]), 0.0), axis=0)

    def _set_backoff(self, backoff: np.ndarray):
        """Tighten the rows of the motion constraint by ``backoff`` (scaled units)."""
        S = self.constraint_points.size
        lo, up = self._bounds()
        c = self.ocp.constraints[2]
        c.lower[:] = np.r_[np.tile(lo[:-1] + backoff, S), lo[-1]]
        c.upper[:] = np.r_[np.tile(up[:-1] - backoff, S), up[-1]]
        self.backoff = backoff

    def solve(self, initial_duration: float | None = None, max_iterations: int | None = None,
              refine: int = 3, per_interval: int = 50) -> FeedforwardSolution:
        """Solve (4.57) from the slow admissible motion through the continuation in the
        regularisation weight. Then, up to ``refine`` times, rows violated between the grid
        points (fine grid of ``per_interval`` steps) are tightened by 1.5 times their
        violation and the OCP is solved again, warm-started: the result satisfies the
        constraints on the fine grid, not only at the constraint points."""
        x0, X, U = self.initial_guess(initial_duration)
        self._set_backoff(np.zeros(len(self._rows)))
        weights = self.ocp.stage_cost.weights
        stages = []
        schedule = list(self.continuation) + [self.regularization]
        for w in schedule:
            weights[...] = w
            sol = self.solver.solve(x0, X, U, max_iterations=max_iterations)
            stages.append({"weight": w, "iterations": sol.iterations, "status": sol.status,
                           "duration": float(sol.x[-1, self.n] * self.N)})
            if np.all(np.isfinite(sol.x)) and sol.constraint_violation < 1e-3:
                X, U = sol.x, sol.u
        result = self._solution(sol, x0, stages)
        for _ in range(int(refine)):
            viol = self.row_violations(result, per_interval)
            if np.all(viol <= 1e-10):
                break
            self._set_backoff(self.backoff + 1.5 * viol + 1e-10 * (viol > 0))
            sol = self.solver.solve(x0, sol.x, sol.u, max_iterations=max_iterations)
            stages.append({"weight": schedule[-1], "iterations": sol.iterations,
                           "status": sol.status, "duration": float(sol.x[-1, self.n] * self.N),
                           "backoff": float(np.max(self.backoff))})
            result = self._solution(sol, x0, stages)
        return result

    def _solution(self, sol: OCPSolution, x0, stages) -> FeedforwardSolution:
        n, N = self.n, self.N
        h = float(sol.x[-1, n])
        return FeedforwardSolution(self, N * h, sol.x[1:, :n] * h ** -np.arange(n),
                                   sol.u[1:, 0] * h**-n, sol, float(x0[n] * N), list(stages))
