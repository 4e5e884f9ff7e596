"""Time-varying level sets {e | V(t, e) <= π²(t)} as terminal regions: LP (3.39), (3.44).

With S(t) = (P(t) + I)^(1/2) (3.37) the level set L_t = {π S⁻¹ ξ : |ξ| <= 1} is
positively invariant for the LTV loop (3.18)+(3.24) and inside the box constraints if

    2π' >= -q(t) π,  q(t) = λ_min(S⁻ᵀ Q~ S⁻¹)                                 (3.39d)
    |x_max,i - x_r,i(t)| >= |σ_i(t)| π,  |x_min,i - x_r,i(t)| >= |σ_i(t)| π     (3.39e-f)
    |u_max,i - u_r,i(t)| >= |κ_i(t)| π,  |u_min,i - u_r,i(t)| >= |κ_i(t)| π     (3.39g-h)

with σ_i, κ_i the rows of S⁻¹ and K S⁻¹; the LP maximises ∫ π over [0, T]. The
nonlinear error dynamics (3.40) need a smaller π~ <= π (3.44): at T the halving scheme
(3.44a-b) until φ_T <= 0 on the whole ellipsoid, before T the largest π~(t) <= π(t)
with φ_t <= 0 on the boundary (3.44c-d, Lemma C.3), backwards in time.

Discretisation: π is piecewise linear on the grid of the Riccati design (π constant for
t >= T, so π'(T+) = 0). (3.39d) and (3.44d) are imposed at both ends of every interval
with that interval's slope, so the interpolant meets them to second order in δt. (3.44d)
is written at the boundary of L~_t; the thesis prints L~_T there, a typo.

"Global" maximisation: the maxima of φ over the ellipsoid (t = T) and over its boundary
(t < T) are taken over a dense deterministic sample (for two states: equally spaced
angles, and radii at T) and refined locally from the best sample. φ is smooth and of low
angular frequency on these small ellipsoids, so this finds the global maximum up to the
refinement tolerance; it is not a certificate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions
from scipy.optimize import minimize

from drake_mpfc.design.riccati import RiccatiDesign
from drake_mpfc.problems.terminal import TimeVaryingTerminalRegion, check_region

__all__ = ["LevelSetCoefficients", "ShrinkingOptions", "LevelSetDesign",
           "ConstantLevelComparison", "level_set_coefficients", "solve_level_set_lp",
           "largest_level_below", "design_level_sets", "constructive_level",
           "ellipsoid_volume", "compare_with_constant_level"]


@dataclass(frozen=True, eq=False)
class LevelSetCoefficients:
    """The data of LP (3.39) on the grid t (all arrays indexed by grid node first)."""

    t: np.ndarray
    q: np.ndarray
    """q(t) = λ_min(S⁻ᵀ Q~ S⁻¹) (3.39d)."""
    S_inv: np.ndarray
    sigma_norms: np.ndarray
    """|σ_i(t)|, rows of S⁻¹, shape (N+1, nx)."""
    kappa_norms: np.ndarray
    """|κ_i(t)|, rows of K S⁻¹, shape (N+1, nu)."""
    state_margins: np.ndarray
    """(|x_min - x_r|, |x_max - x_r|), shape (N+1, 2, nx)."""
    input_margins: np.ndarray
    """(|u_min - u_r|, |u_max - u_r|), shape (N+1, 2, nu)."""

    @property
    def bound(self) -> np.ndarray:
        """min over (3.39e-h) of margin / row norm: the largest π each node allows."""
        ratios = [self.state_margins / self.sigma_norms[:, None, :],
                  self.input_margins / self.kappa_norms[:, None, :]]
        with np.errstate(divide="ignore"):
            return np.min(np.concatenate([r.reshape(len(self.t), -1) for r in ratios], 1), 1)

    def log_growth(self) -> np.ndarray:
        """log c_k of (3.39d) at both ends of [t_k, t_k+1]: π_k <= c_k π_k+1."""
        return _log_growth(-self.q, np.diff(self.t))


def level_set_coefficients(riccati: RiccatiDesign) -> LevelSetCoefficients:
    """S⁻¹, q, |σ_i|, |κ_i| and the constraint margins of (3.37)-(3.39) on the grid."""
    ref, model = riccati.reference, riccati.reference.model
    w, U = np.linalg.eigh(riccati.P + np.eye(riccati.nx))
    S_inv = (U * w[:, None, :] ** -0.5) @ np.swapaxes(U, -1, -2)  # (3.37), symmetric
    q = np.linalg.eigvalsh(S_inv @ riccati.Q_tilde @ S_inv)[:, 0]
    sigma = np.linalg.norm(S_inv, axis=-1)
    kappa = np.linalg.norm(riccati.K @ S_inv, axis=-1)
    x_r, u_r = ref.state_and_input(riccati.t)
    sb, ib = model.state_bounds, model.input_bounds
    state = np.stack([np.abs(sb.lower - x_r), np.abs(sb.upper - x_r)], axis=1)
    inputs = np.stack([np.abs(ib.lower - u_r), np.abs(ib.upper - u_r)], axis=1)
    return LevelSetCoefficients(riccati.t, q, S_inv, sigma, kappa, state, inputs)


def _log_growth(gamma, dt) -> np.ndarray:
    """log c_k for the condition 2π π' >= γ π² imposed at both ends of each interval.

    Left end: π_k+1 >= (1 + γ_k δt/2) π_k; right end: π_k <= (1 - γ_k+1 δt/2) π_k+1.
    """
    left = 1.0 + 0.5 * gamma[:-1] * dt
    right = 1.0 - 0.5 * gamma[1:] * dt
    if np.any(right <= 0):
        k = int(np.argmin(right))
        raise ValueError(f"V grows too fast at t index {k + 1} for any level on this grid "
                         f"(γ δt/2 = {0.5 * gamma[k + 1] * dt[k]:.3g} >= 1); refine the grid")
    with np.errstate(divide="ignore"):
        log_left = np.where(left > 0, -np.log(np.where(left > 0, left, 1.0)), np.inf)
    return np.minimum(log_left, np.log(right))


def largest_level_below(cap, log_c) -> np.ndarray:
    """The largest π with π_k <= cap_k and π_k <= c_k π_k+1: π_k = min_j>=k cap_j ∏ c_i.

    The feasible set of these constraints is closed under componentwise maxima, so this
    greatest element is also the optimum of LP (3.39) (and of (3.44c-d) for fixed c).
    """
    cap = np.asarray(cap, dtype=float)
    L = np.concatenate([[0.0], np.cumsum(log_c)])
    a = np.log(np.maximum(cap, 1e-300)) + L
    return np.where(cap > 0, np.exp(np.minimum.accumulate(a[::-1])[::-1] - L), 0.0)


def solve_level_set_lp(coef: LevelSetCoefficients, tolerance: float = 1e-9):
    """LP (3.39) as one MathematicalProgram (variables π_0..π_N), solved by Clarabel.

    Returns (π, info) with info = dict(status, iterations, solve_time, objective,
    raw_violation). The interior-point solution is feasible to the solver tolerance; a
    backward pass π_k <- min(π_k, bounds) (`largest_level_below`) removes that residue
    so that every constraint of (3.39) holds exactly.
    """
    t, n = coef.t, coef.t.size
    dt = np.diff(t)
    k = np.arange(n - 1)
    # (3.39d) at both ends of each interval, rows scaled by δt/2.
    rows = [np.concatenate([k, k, n - 1 + k, n - 1 + k])]
    cols = [np.concatenate([k, k + 1, k, k + 1])]
    vals = [np.concatenate([0.5 * coef.q[:-1] * dt - 1.0, np.ones(n - 1), -np.ones(n - 1),
                            1.0 + 0.5 * coef.q[1:] * dt])]
    lower, upper = [np.zeros(2 * (n - 1))], [np.full(2 * (n - 1), np.inf)]
    # (3.39e-h): |σ_i| π <= margin, rows scaled by the margin; unbounded components skipped.
    nrow = 2 * (n - 1)
    norms = [coef.sigma_norms[:, None, :], coef.kappa_norms[:, None, :]]
    for margins, norm in zip((coef.state_margins, coef.input_margins), norms):
        ratio = np.broadcast_to(norm, margins.shape) / margins
        node = np.broadcast_to(np.arange(n)[:, None, None], margins.shape)
        keep = np.isfinite(margins) & (ratio > 0)
        m = int(keep.sum())
        rows.append(nrow + np.arange(m))
        cols.append(node[keep])
        vals.append(ratio[keep])
        lower.append(np.full(m, -np.inf))
        upper.append(np.ones(m))
        nrow += m
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(nrow, n))
    weights = np.zeros(n)  # trapezoidal ∫ π (3.39a)
    weights[:-1] += 0.5 * dt
    weights[1:] += 0.5 * dt
    prog = MathematicalProgram()
    pi = prog.NewContinuousVariables(n, "pi")
    prog.AddLinearCost(-weights / t[-1], 0.0, pi)
    prog.AddBoundingBoxConstraint(0.0, np.inf, pi)  # (3.39c)
    prog.AddLinearConstraint(A, np.concatenate(lower), np.concatenate(upper), pi)
    solver = ClarabelSolver()
    options = SolverOptions()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(solver.solver_id(), key, tolerance)
    result = solver.Solve(prog, None, options)
    if not result.is_success():
        raise ValueError(f"LP (3.39) failed: {result.get_solution_result()}")
    raw = result.GetSolution(pi)
    Ar = A @ raw
    violation = max(float(np.max(np.maximum(np.concatenate(lower) - Ar, 0.0))),
                    float(np.max(np.maximum(Ar - np.concatenate(upper), 0.0))),
                    float(np.max(np.maximum(-raw, 0.0))))
    level = largest_level_below(np.minimum(np.maximum(raw, 0.0), coef.bound),
                                coef.log_growth())
    details = result.get_solver_details()
    info = dict(status=str(result.get_solution_result()), iterations=int(details.iterations),
                solve_time=float(details.solve_time), objective=float(weights @ level),
                raw_violation=violation, rows=nrow)
    return level, info


def constructive_level(riccati: RiccatiDesign) -> np.ndarray:
    """The feasible π of the proof of Lemma 3.3 on the grid: with ρ the radius of the
    largest ball {|e| <= ρ} inside the state and input constraints for all t,
    π(t) = ρ/2 + ρ (T t - t²/2)/T² (so π(0) = ρ/2, π(T) = ρ, π' >= 0, π'(T) = 0).
    Since V >= |e|², V <= π² implies |e| <= ρ."""
    coef = level_set_coefficients(riccati)
    gains = np.linalg.norm(riccati.K, axis=-1)
    with np.errstate(divide="ignore"):
        rho = min(float(np.min(coef.state_margins)),
                  float(np.min(coef.input_margins / gains[:, None, :])))
    t, T = riccati.t, riccati.T
    return 0.5 * rho + rho * (T * t - 0.5 * t**2) / T**2


@dataclass(frozen=True)
class ShrinkingOptions:
    """Settings of the shrinking (3.44) of π to π~."""

    directions: int = 128
    """Samples of the unit sphere (equally spaced angles for two states)."""
    radii: int = 64
    """Radial samples of the ellipsoid for the maximisation of φ_T (3.44b)."""
    refinement: int = 20
    """Golden-section steps on the angle (two states) after the sampling."""
    decay_fraction: float = 0.5
    """ε = decay_fraction · q(T) in φ_T (3.43). With ε = q(T), as the text suggests, the
    quadratic part of φ_T is only semidefinite and the cubic remainder makes φ_T > 0
    along one direction at every level, so (3.44b) would admit no π~(T) > 0."""
    max_halvings: int = 60
    max_sweeps: int = 30
    tolerance: float = 1e-10
    """Relative change of π~ at which the backward sweeps stop."""
    chunk: int = 1024
    """Grid nodes per vectorised evaluation (memory)."""

    def __post_init__(self):
        if self.directions < 8 or self.radii < 2:
            raise ValueError("need at least 8 directions and 2 radii")
        if not 0.0 < self.decay_fraction < 1.0:
            raise ValueError(f"decay_fraction must lie in (0, 1), got {self.decay_fraction}")


class _ErrorDynamics:
    """φ-functions of the nonlinear error dynamics (3.40) under u = K(t)e + u_r(t) on the
    grid: G(t, e) = 2eᵀ(P+I)Φ(t, e) - eᵀQ~e = V'(t, e) along (3.40)."""

    def __init__(self, riccati: RiccatiDesign, S_inv, options: ShrinkingOptions):
        ref = riccati.reference
        self.model = ref.model
        self.Q_tilde = riccati.Q_tilde
        self.x_r, self.u_r = ref.state_and_input(riccati.t)
        self.f_r = self.model.f(self.x_r, self.u_r)
        self.K = riccati.K
        self.A_cl = riccati.A + riccati.B @ riccati.K
        self.M = riccati.P + np.eye(riccati.nx)
        self.S_inv = S_inv
        self.options = options
        nx = riccati.nx
        if nx == 2:
            angle = 2.0 * np.pi * np.arange(options.directions) / options.directions
            self.directions = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        else:
            z = np.random.default_rng(0).standard_normal((options.directions, nx))
            self.directions = z / np.linalg.norm(z, axis=-1, keepdims=True)

    def G(self, idx, e) -> np.ndarray:
        """G at nodes idx (shape (m,)) for errors e of shape (m, s, nx)."""
        u = self.u_r[idx, None] + e @ np.swapaxes(self.K[idx], -1, -2)
        Phi = (self.model.f(self.x_r[idx, None] + e, u) - self.f_r[idx, None]
               - e @ np.swapaxes(self.A_cl[idx], -1, -2))
        return np.sum((2.0 * (e @ self.M[idx]) * Phi) - (e @ self.Q_tilde) * e, axis=-1)

    def _points(self, idx, r, xi):
        """e = r S⁻¹ ξ for unit (or inner) ξ of shape (m, s, nx); S⁻¹ is symmetric."""
        return r[:, None, None] * (xi @ self.S_inv[idx])

    def boundary_max(self, idx, r) -> np.ndarray:
        """max of G over the boundary {V(t_k, e) = r_k²} at the nodes idx."""
        out = np.empty(idx.size)
        d = self.directions
        for start in range(0, idx.size, self.options.chunk):
            sl = slice(start, start + self.options.chunk)
            ii, rr = idx[sl], r[sl]
            xi = np.broadcast_to(d, (ii.size,) + d.shape)
            values = self.G(ii, self._points(ii, rr, xi))
            best = np.argmax(values, axis=1)
            top = values[np.arange(ii.size), best]
            if d.shape[1] == 2 and self.options.refinement > 0:
                top = np.maximum(top, self._golden(ii, rr, best))
            out[sl] = top
        return out

    def _golden(self, idx, r, best) -> np.ndarray:
        """Golden-section refinement of the angle around the best sample."""
        h = 2.0 * np.pi / self.options.directions
        center = 2.0 * np.pi * best / self.options.directions
        a, b = center - h, center + h
        g = 0.5 * (math.sqrt(5.0) - 1.0)

        def value(theta):
            xi = np.stack([np.cos(theta), np.sin(theta)], axis=-1)[:, None, :]
            return self.G(idx, self._points(idx, r, xi))[:, 0]

        c, d = b - g * (b - a), a + g * (b - a)
        fc, fd = value(c), value(d)
        for _ in range(self.options.refinement):
            left = fc > fd  # the maximum lies in [a, d]: drop (d, b]; else drop [a, c)
            a, b = np.where(left, a, c), np.where(left, d, b)
            c, d = np.where(left, b - g * (b - a), d), np.where(left, c, a + g * (b - a))
            fp = value(np.where(left, c, d))
            fc, fd = np.where(left, fp, fd), np.where(left, fc, fp)
        return np.maximum(fc, fd)

    def ellipsoid_max(self, k: int, level: float, epsilon: float) -> float:
        """max of φ_T(e) = G(t_k, e) + ε eᵀ(P+I)e over {0 < V(t_k, e) <= level²} (3.44b)."""
        idx = np.array([k])
        rho = np.arange(1, self.options.radii + 1) / self.options.radii
        xi = (rho[:, None, None] * self.directions[None]).reshape(1, -1, self.M.shape[-1])
        e = self._points(idx, np.array([level]), xi)
        phi = self.G(idx, e) + epsilon * level**2 * np.sum(xi**2, axis=-1)
        j = int(np.argmax(phi[0]))
        best = float(phi[0, j])

        def negative(z):  # e = level ρ S⁻¹ w/|w|, ρ in [0, 1]
            w = z[1:] / max(np.linalg.norm(z[1:]), 1e-300)
            ee = self._points(idx, np.array([level * z[0]]), w[None, None, :])
            return -float(self.G(idx, ee)[0, 0] + epsilon * (level * z[0]) ** 2)

        w0 = xi[0, j] / np.linalg.norm(xi[0, j])
        z0 = np.concatenate([[np.linalg.norm(xi[0, j])], w0])
        bounds = [(0.0, 1.0)] + [(None, None)] * w0.size
        res = minimize(negative, z0, method="L-BFGS-B", bounds=bounds)
        # φ_T(0) = 0: a refinement that runs into the centre says nothing about e != 0.
        return max(best, -float(res.fun)) if res.x[0] > 1e-6 else best


@dataclass(frozen=True, eq=False)
class LevelSetDesign(TimeVaryingTerminalRegion):
    """π(t) of LP (3.39) and π~(t) of (3.44) on the grid of `riccati`, and the terminal
    region L~_t = {e | eᵀ(P(t) + I)e <= π~²(t)} as a function of t >= 0.

    A `TimeVaryingTerminalRegion`: a `TrackingProblem` takes it as its terminal set.
    """

    riccati: RiccatiDesign
    coefficients: LevelSetCoefficients
    pi: np.ndarray
    pi_tilde: np.ndarray
    epsilon: float
    """Decay rate at T: V' <= -ε V on L~_T along (3.40)."""
    lp_info: dict
    shrink_info: dict
    options: ShrinkingOptions

    @property
    def t(self) -> np.ndarray:
        return self.riccati.t

    def _interp(self, values, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if np.any(t < 0):
            raise ValueError("the design is defined for t >= 0")
        return np.interp(t, self.t, values)  # constant beyond T

    def pi_at(self, t) -> np.ndarray:
        """π(t), piecewise linear, π(t) = π(T) for t >= T."""
        return self._interp(self.pi, t)

    def pi_tilde_at(self, t) -> np.ndarray:
        """π~(t), piecewise linear, π~(t) = π~(T) for t >= T."""
        return self._interp(self.pi_tilde, t)

    def terminal_region(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(P(t) + I, π~(t)): the set eᵀ(P(t) + I)e <= π~(t)²."""
        return self.riccati.shape_matrix(t), self.pi_tilde_at(t)

    def at(self, t: float, n: int | None = None) -> tuple[np.ndarray, float]:
        """(P(t) + I, π~(t)) at one time, checked (the terminal-set vocabulary)."""
        return check_region(self.terminal_region(float(t)), float(t), n)

    def contains(self, t, e, tilde: bool = True) -> np.ndarray:
        """Whether V(t, e) <= π~²(t) (or π²(t) with tilde=False)."""
        level = self.pi_tilde_at(t) if tilde else self.pi_at(t)
        return self.riccati.V(t, e) <= level**2

    def volume(self, tilde: bool = True) -> np.ndarray:
        """vol(L~_t) (or vol(L_t)) on the grid (the area for two states)."""
        return ellipsoid_volume(self.riccati.P + np.eye(self.riccati.nx),
                                self.pi_tilde if tilde else self.pi)


def ellipsoid_volume(M, level) -> np.ndarray:
    """Volume of {e | eᵀ M e <= level²}: vol(unit ball) level^n / sqrt(det M)."""
    M = np.asarray(M, dtype=float)
    n = M.shape[-1]
    ball = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
    return ball * np.asarray(level, dtype=float) ** n / np.sqrt(np.linalg.det(M))


def _terminal_level(dyn: _ErrorDynamics, pi_T: float, epsilon: float, options):
    """Halving scheme for (3.44a-b): π~(T) = π(T)/2^j with the first j where φ_T* <= 0."""
    k = dyn.M.shape[0] - 1
    level = pi_T
    for halvings in range(options.max_halvings + 1):
        phi = dyn.ellipsoid_max(k, level, epsilon)
        if phi <= 0.0:
            return level, halvings, phi
        level *= 0.5
    raise ValueError(f"(3.44b) not met after {options.max_halvings} halvings of π(T)")


def _backward_pass(cap, dt, a, b, r_bar) -> np.ndarray:
    """One backward pass of (3.44c-d) with γ_k(r) ≈ a_k + b_k (r - r̄_k) near r̄_k.

    π~_k = min(cap_k, x, π~_k+1 (1 - γ_k+1(π~_k+1) δt/2)) with x the largest level meeting
    the left-end condition x (1 + γ_k(x) δt/2) <= π~_k+1 (a contraction of factor O(δt)).
    """
    n = cap.size
    cap, dt, a, b, r_bar = (np.asarray(v, dtype=float).tolist() for v in (cap, dt, a, b, r_bar))
    out = [0.0] * n
    out[-1] = cap[-1]
    for k in range(n - 2, -1, -1):
        nxt, h = out[k + 1], 0.5 * dt[k]
        right = nxt * (1.0 - h * (a[k + 1] + b[k + 1] * (nxt - r_bar[k + 1])))
        x = nxt
        for _ in range(4):
            denominator = 1.0 + h * (a[k] + b[k] * (x - r_bar[k]))
            if denominator <= 0.0:
                x = float("inf")
                break
            x = nxt / denominator
        out[k] = min(cap[k], x, right)
    return np.array(out)


def _shrink(dyn: _ErrorDynamics, pi, pi_T: float, t, options: ShrinkingOptions):
    """(3.44c-d) backwards in time: the largest π~ <= π meeting 2π~ π~' >= max G on ∂L~_t
    at both ends of each interval. γ_k(r) = max G / r² is linearised in r (secant
    updates) and the backward recursion repeated until π~ settles."""
    n = t.size
    dt = np.diff(t)
    cap = np.array(pi, dtype=float)
    cap[-1] = pi_T
    nodes = np.arange(n)
    r_bar = cap.copy()
    gamma = dyn.boundary_max(nodes, r_bar) / r_bar**2
    r_aux = 0.9 * r_bar
    slope = (dyn.boundary_max(nodes, r_aux) / r_aux**2 - gamma) / (r_aux - r_bar)
    evaluations = 2
    for sweep in range(1, options.max_sweeps + 1):
        level = _backward_pass(cap, dt, gamma, slope, r_bar)
        change = np.abs(level - r_bar) / level
        if np.max(change) <= options.tolerance:
            break
        g_new = dyn.boundary_max(nodes, level) / level**2
        evaluations += 1
        moved = np.abs(level - r_bar) > 1e-9 * level
        slope = np.where(moved, (g_new - gamma) / np.where(moved, level - r_bar, 1.0), slope)
        r_bar, gamma = level, g_new
    else:
        raise ValueError(f"the shrinking (3.44c-d) did not settle in {options.max_sweeps} "
                         f"sweeps (largest relative change {change.max():.3g})")
    # Residual of the discrete (3.44d) with G evaluated afresh at the final levels.
    g = dyn.boundary_max(nodes, level)
    rate = np.diff(level) / dt
    residual = np.maximum(g[:-1] - 2 * level[:-1] * rate, g[1:] - 2 * level[1:] * rate)
    return level, dict(sweeps=sweep, evaluations=evaluations + 1,
                       residual=float(np.max(residual / level[1:] ** 2)))


def design_level_sets(riccati: RiccatiDesign,
                      options: ShrinkingOptions | None = None) -> LevelSetDesign:
    """π(t) by LP (3.39) and π~(t) <= π(t) by (3.44) on the grid of `riccati`."""
    options = ShrinkingOptions() if options is None else options
    coef = level_set_coefficients(riccati)
    pi, lp_info = solve_level_set_lp(coef)
    if np.any(pi <= 0):
        raise ValueError("LP (3.39) gives π(t) = 0 somewhere: the reference touches a bound")
    dyn = _ErrorDynamics(riccati, coef.S_inv, options)
    epsilon = options.decay_fraction * float(coef.q[-1])
    pi_T, halvings, phi = _terminal_level(dyn, float(pi[-1]), epsilon, options)
    pi_tilde, info = _shrink(dyn, pi, pi_T, riccati.t, options)
    info.update(halvings=halvings, phi_T_max=phi)
    return LevelSetDesign(riccati, coef, pi, pi_tilde, epsilon, lp_info, info, options)


@dataclass(frozen=True, eq=False)
class ConstantLevelComparison:
    """vol(L~_t) of the time-varying design against the largest constant level c with
    {V(t, e) <= c²} meeting the same conditions (constraints, invariance of (3.40) for
    t < T, decay at T)."""

    t: np.ndarray
    c: float
    volume_time_varying: np.ndarray
    volume_constant: np.ndarray

    @property
    def mean_ratio(self) -> float:
        """Time average of vol(L~_t) / vol({V <= c²}) over [0, T]."""
        ratio = self.volume_time_varying / self.volume_constant
        return float(np.trapezoid(ratio, self.t) / (self.t[-1] - self.t[0]))


def compare_with_constant_level(design: LevelSetDesign, bisections: int = 30,
                                options: ShrinkingOptions | None = None
                                ) -> ConstantLevelComparison:
    """The gain of time-varying terminal regions (Section 3.5.5): c is the largest
    constant with c <= min_t of the bounds (3.39e-h), c <= π~(T) (decay at T, (3.44b)),
    and max over ∂{V(t, ·) = c²} of V' along (3.40) <= 0 at every node before T."""
    options = design.options if options is None else options
    riccati = design.riccati
    dyn = _ErrorDynamics(riccati, design.coefficients.S_inv, options)
    nodes = np.arange(riccati.t.size - 1)
    top = min(float(np.min(design.coefficients.bound)), float(design.pi_tilde[-1]))

    # Feasible levels of each node are taken to form an interval [0, c_k]: nodes feasible at
    # an upper bracket stay feasible below it, so bisection only revisits the others.
    def infeasible(c, idx):
        return idx[dyn.boundary_max(idx, np.full(idx.size, c)) > 0.0]

    hi, lo = None, top
    active = infeasible(lo, nodes)
    while active.size:
        hi, lo = lo, 0.5 * lo
        if lo < 1e-12 * top:
            raise ValueError("no positive constant level is invariant for (3.40)")
        active = infeasible(lo, active)
    if hi is not None:
        active = infeasible(hi, nodes)
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            bad = infeasible(mid, active)
            lo, hi, active = (mid, hi, active) if bad.size == 0 else (lo, mid, bad)
        if infeasible(lo, nodes).size:
            raise ValueError("the constant level found is not invariant at every node")
    M = riccati.P + np.eye(riccati.nx)
    return ConstantLevelComparison(riccati.t, lo, ellipsoid_volume(M, design.pi_tilde),
                                   ellipsoid_volume(M, np.full(riccati.t.size, lo)))
