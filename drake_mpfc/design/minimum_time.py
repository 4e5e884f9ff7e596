"""Optimal exact feedforward path following of flat systems: the OCP (4.57) (Section 4.4).

`MinimumTimeFeedforward` is the OCP (4.57) with F = 0 on the SQP core (Clarabel): free end
time by time scaling, z2 >= 0, rest-to-rest end conditions, u = Ψ(z) ∈ U, x = Φ(z) ∈ X,
v ∈ V, along a `PathProjection`; its `FeedforwardSolution` gives z(t), x(t) = Φ(z(t)),
u(t) = Ψ(z(t)) exactly between the grid points, from `chain_flow`, the exact flow of the
integrator chain (4.57b) under a constant v.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drake_mpfc.bounds import Box
from drake_mpfc.design.consistency import PathConsistencyError, steady_state_consistency
from drake_mpfc.design.flat_systems import seed_jets, taylor_coefficients
from drake_mpfc.design.path_projection import PathProjection, ProjectedMaps
from drake_mpfc.ocp.problem import OCP, NodeConstraint, ResidualCost, TerminalCost
from drake_mpfc.ocp.sets import TerminalEquality
from drake_mpfc.ocp.sqp import OCPSolution, SQPOptions, SQPSolver

__all__ = ["MinimumTimeFeedforward", "FeedforwardSolution", "chain_flow"]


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
        q = seed_jets(np.repeat(np.column_stack([X[:, :n + 1], U[:, 0]]), S, 0), directions,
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
            C = np.stack([taylor_coefficients(r, 1, m, M * S) for r in rows] +
                         [taylor_coefficients(vrow, 1, m, M * S)], axis=-1)  # (2, m, M S, R+1)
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
