"""The MPFC problem: state-space MPFC (5.6) and output MPFC (5.19) as a description.

The path parameter θ is the first state of a timing law z' = l(z, v); the OCP
optimises the real input u and the virtual input v together on the augmented system
(5.17) x_a = (x, z), u_a = (u, v):

    min  int_0^Tp F(e, [e'], θ, u - ũ, v) dt + E(θ(Tp))                      (5.5)/(5.19a)
    s.t. x' = f(x, u), z' = l(z, v), x in X, u in U, z in Z, v in V          (5.6b-h)
         e = h(x) - p(θ)  (h = identity for a state-space path)
         (x, z)(Tp) in E  (zero path, ellipsoid + polytope, or none)

F is quadratic (5.11), Remark 5.2: ||(e, e', θ)||^2_Q + ||(u - ũ, v)||^2_R with the
input offset ũ (the steady input at the path's end). With a speed reference θ'_ref(θ)
(velocity assignment, Faulwasser & Findeisen, IEEE TAC 2016) the θ entry of the residual
is θ' - θ'_ref(θ) instead of θ; with a posture q_rest the residual ends with q - q_rest
(a redundant arm: more joints than outputs). The residuals' curvature along
θ (p'', p''' θ') enters the SQP Hessian: the problem is flat in the direction of
progress and plain Gauss–Newton crawls along it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drake_mpfc.bounds import Box, check_conditioning, check_inside, check_weight
from drake_mpfc.ocp.problem import OCP, ResidualCost, StackedDynamics
from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality, TerminalPolytope
from drake_mpfc.ocp.shooting import linearize
from drake_mpfc.paths import Path
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.plants.disturbance import InputDisturbanceModel
from drake_mpfc.timing import FirstOrderTimingLaw, IntegratorChainTimingLaw, TimingLaw

from .end_penalties import EndPenalty
from .plant_problem import PlantProblem
from .speed_reference import SpeedReference, as_speed_reference
from .terminal import EllipsoidTerminalRegion, ZeroTerminalConstraint


@dataclass
class MPFCProblem(PlantProblem):
    """Description of an MPFC problem (the thesis's data, no solver state).

    The OCP (5.6), with the output path error $e = h(x) - p(\\theta)$ of (5.19):

    $$\\min_{u, v} \\int_0^{T_p} F(e, \\dot e, \\theta, u - \\tilde u, v)\\,dt +
      E(\\theta(T_p)) \\quad \\text{s.t.}\\quad \\dot x = f(x, u),\\;
      \\dot z = l(z, v),\\; x \\in X,\\; u \\in U,\\; z \\in Z,\\; v \\in V,\\;
      (x, z)(T_p) \\in \\mathcal{E}$$

    with $F$ quadratic (5.11): $\\|(e, \\dot e, \\theta)\\|_Q^2 + \\|(u - \\tilde u, v)\\|_R^2$.

    Attributes:
        plant: the plant model (f, Jacobians, h, bounds); any smooth output y = h(x),
            e.g. a tool position (a `SymbolicPlantModel` generates its derivatives).
        path: the path p on [θ0, θ1] (in the output space, or the state space).
        timing: the timing law; θ = z1.
        Q: weights on (e, [e'], θ): size ny+1 (state-space / no e') or 2 ny+1.
        R: weights on (u - ũ, v), size nu+1.
        u_offset: ũ (default zeros).
        horizon, intervals, substeps, state_scale, input_scale, soft_penalty: the
            `Discretisation` (keyword-only): T_p, the OCP grid, RK4 steps per interval,
            the solver's scaling of (x, z) and (u, v) (None: from the bounds of x, of u,
            of Z (θ from the path's domain) and V, `solver_scales`), the soft bounds'
            penalty.
        check_model: compare the plant's Jacobians with finite differences here
            (`PlantProblem`, keyword-only); False skips it.
        error_derivative: put e' = dh/dx f - p'(θ) θ' in the cost (output MPFC, Remark 5.2).
        v_bounds, z_bounds: V and Z (Z defaults to θ in the path's domain, θ' >= 0 for chains).
        terminal: None, `ZeroTerminalConstraint()` (e(T_p) = 0, and e'(T_p) = 0 with e'
            in the cost: the zero-path-error manifold, Corollary 5.1) or, for a linear
            output y = C x only, an `EllipsoidTerminalRegion` (5.25), e.g. the region of
            Appendix F. e' at T_p is evaluated with the input held at ũ: with e', the zero
            terminal constraint needs y' independent of u (relative degree >= 2).
        end_penalty: an `EndPenalty` E(θ) (5.12), e.g. `PowerEndPenalty(η, k)`, or None.
        periodic_states: indices of plant states that are angles (q ≡ q + 2π).
        input_weight_semidefinite: accept an R that is only positive semidefinite on u
            (e.g. R = 0). The stability results of 5.1-5.2 assume R > 0; the ship of
            5.2.3 puts no weight on u, v, θ, since on the zero-path-error manifold the
            inputs are unique, (4.47). The SQP's QPs stay strictly convex through its
            Hessian regularisation.
    """

    plant: PlantModel
    path: Path
    timing: TimingLaw
    Q: np.ndarray
    R: np.ndarray
    u_offset: np.ndarray | None = None
    error_derivative: bool = False
    v_bounds: tuple[float, float] = (-np.inf, np.inf)
    z_bounds: Box | None = None
    terminal: object | None = None
    end_penalty: EndPenalty | None = None
    periodic_states: tuple[int, ...] = ()
    hard_state_bounds: bool = False
    """Impose the plant's state bounds as hard constraints at nodes 1..N; otherwise they
    are soft (exact L1 penalty ``soft_penalty``, one slack per node and bound), which
    keeps the QP feasible from any start but adds variables and rows to every QP."""
    hard_path_state_bounds: bool = False
    """Impose z in Z as hard constraints: fewer QP variables, and θ' >= 0, θ <= θ1
    exactly at the nodes. The timing law is linear, so the QP stays feasible wherever
    the previous plan is a plan on the new grid: with δ = h, or with δ < h on the
    MPFC's grid fixed in time. A grid shifted by δ < h may have no successor for a plan
    that stopped exactly at a bound of Z (θ <= 0 with θ' >= 0 at the end of the path).
    With θ' >= 0 hard, θ never decreases along a prediction, so θ in [θ0, θ1] is
    imposed as θ <= θ1 at the last node only."""
    state_bounds: Box | None = None
    """Bounds on x used in the OCP (default: the plant's), e.g. tightened by a margin."""
    terminal_law: object | None = None
    """Optional (x, z) -> (u, v), the safe law applied when no prediction is left."""
    input_weight_semidefinite: bool = False
    speed_reference: SpeedReference | float | object | None = None
    """Velocity assignment: θ'_ref(θ), a number, a callable of θ (differentiated exactly by
    jets) or a `SpeedReference` such as `tool_speed_reference(path, speed)` (θ'_ref =
    speed / |p'(θ)|: the output moves at ``speed`` along the path). Needs an
    integrator-chain timing law. The residual's θ entry becomes θ' - θ'_ref(θ), weighted
    by the θ entry of Q (the last one); the progress term θ is dropped. Where the
    constraints forbid θ'_ref the optimum is slower and keeps them."""
    posture: np.ndarray | None = None
    """q_rest of a joint-space posture term (q - q_rest)^T W (q - q_rest), q the first
    len(posture) states (the positions of x = (q, q')), appended to the residual. With more
    joints than outputs it fixes the self-motion the path error leaves free."""
    posture_weight: np.ndarray | float = 1e-2
    """W of the posture term: a number (W = w I), its diagonal or the matrix. The default
    1e-2 [1/rad^2] is small against path-error weights of 1e4 and more: it moves the tool
    by micrometres and only selects a posture among those on the path."""
    output_constant_jacobian: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        super().__post_init__()
        pl = self.plant
        if self.path.dim != pl.ny:
            raise ValueError(f"path dimension {self.path.dim} != plant output dimension {pl.ny}")
        self.check_plant(pl)
        if self.error_derivative and not isinstance(self.timing, IntegratorChainTimingLaw):
            raise ValueError("e' in the cost needs θ' as a state: an integrator-chain timing law")
        ne = pl.ny * (2 if self.error_derivative else 1)
        self.Q = check_weight(self.Q, "Q", ne + 1)
        self.R = check_weight(self.R, "R", pl.nu + 1)
        if np.linalg.eigvalsh(self.Q[:ne, :ne]).min() <= 0:
            raise ValueError("Q must be positive definite on the path error")
        check_conditioning(self.Q[:ne, :ne], "Q on the path error")
        if not self.input_weight_semidefinite:
            if np.linalg.eigvalsh(self.R[: pl.nu, : pl.nu]).min() <= 0:
                raise ValueError("R must be positive definite on the input (or set "
                                 "input_weight_semidefinite)")
            check_conditioning(self.R[: pl.nu, : pl.nu], "R on the input")
        self.u_offset = (np.zeros(pl.nu) if self.u_offset is None
                         else check_inside(pl.check_input(self.u_offset, "u_offset"),
                                           pl.input_bounds, "u_offset", pl.input_names))
        lo, hi = map(float, self.v_bounds)
        if not lo <= hi:
            raise ValueError(f"v_bounds inverted: {self.v_bounds}")
        self.v_bounds = (lo, hi)
        if self.z_bounds is None:
            self.z_bounds = self.timing.state_bounds(*self.path.domain)
        if self.z_bounds.size != self.timing.nz:
            raise ValueError(f"z_bounds must have {self.timing.nz} entries")
        self.output_constant_jacobian = pl.constant_output_jacobian()
        if self.output_constant_jacobian is None:
            self._check_nonlinear_output_options()
        self._check_terminal_rate()
        if isinstance(self.timing, FirstOrderTimingLaw):
            self._check_state_space_assumptions()
        for i in self.periodic_states:
            if not 0 <= i < pl.nx:
                raise ValueError(f"periodic state index {i} out of range")
            if self.output_constant_jacobian is None:  # h(x + 2π e_i) = h(x) is needed
                x = np.random.default_rng(1).normal(size=(4, pl.nx))
                if not np.allclose(pl.h(x + 2 * np.pi * np.eye(pl.nx)[i]), pl.h(x),
                                   atol=1e-9):
                    raise ValueError(f"periodic state {i} ({pl.state_names[i]}): the output "
                                     "must be 2π-periodic in it")
        if not (isinstance(self.terminal, (ZeroTerminalConstraint, EllipsoidTerminalRegion))
                or self.terminal is None):
            raise TypeError("terminal must be None, a ZeroTerminalConstraint or an "
                            f"EllipsoidTerminalRegion, got {type(self.terminal).__name__}")
        if not (self.end_penalty is None or isinstance(self.end_penalty, EndPenalty)):
            raise TypeError("end_penalty must be None or an EndPenalty (e.g. "
                            f"PowerEndPenalty(eta, k)), got {type(self.end_penalty).__name__}")
        if self.terminal_law is None and isinstance(self.terminal, EllipsoidTerminalRegion):
            self.terminal_law = self.terminal.terminal_law
        self.speed_reference = as_speed_reference(self.speed_reference)
        if self.speed_reference is not None and not (
                isinstance(self.timing, IntegratorChainTimingLaw) and self.timing.nz >= 2):
            raise ValueError("a speed reference needs θ' as a state: an integrator-chain "
                             "timing law of order >= 2")
        if self.posture is not None:
            self.posture = np.asarray(self.posture, dtype=float).reshape(-1)
            k = self.posture.size
            if not (0 < k <= pl.nx and np.all(np.isfinite(self.posture))):
                raise ValueError(f"posture must be 1..{pl.nx} finite numbers, got {k}")
            W = np.asarray(self.posture_weight, dtype=float)
            W = W * np.eye(k) if W.ndim == 0 else (np.diag(W) if W.ndim == 1 else W)
            self.posture_weight = check_weight(W, "posture_weight", k)

    def _check_nonlinear_output_options(self):
        """The terminal options of a nonlinear output y = h(x): none, or the zero-path-error
        manifold (`_check_terminal_rate`). The ellipsoid (5.25) is designed for a linear
        output."""
        if isinstance(self.terminal, EllipsoidTerminalRegion):
            raise ValueError("the ellipsoidal terminal region (5.25) needs a linear output "
                             "y = C x; with a nonlinear output use terminal=None or "
                             "ZeroTerminalConstraint()")

    def _check_terminal_rate(self):
        """e'(T_p) = 0 is evaluated with the input held at ũ: y' must not depend on u."""
        if isinstance(self.terminal, ZeroTerminalConstraint) and self.error_derivative:
            pl = self.plant
            lo, hi = pl.state_bounds.lower, pl.state_bounds.upper
            rng = np.random.default_rng(0)
            x = np.clip(rng.normal(size=(4, pl.nx)), lo, hi)
            u = np.clip(rng.normal(size=(4, pl.nu)), pl.input_bounds.lower,
                        pl.input_bounds.upper)
            _, y_x, y_u = pl.output_rate(x, u)
            if np.abs(y_u).max() > 1e-9 * (1.0 + np.abs(y_x).max()):
                raise ValueError("e'(T_p) = 0 in the terminal constraint needs y' independent "
                                 "of u (relative degree >= 2), but ∂y'/∂u != 0; use "
                                 "terminal=None or drop e' from the cost")

    def _check_state_space_assumptions(self, samples: int = 2001):
        """Assumptions 5.1-5.3 of the state-space MPFC (5.6), checked on a grid."""
        theta0, theta1 = self.path.domain
        self.timing.check_forward_motion(theta0, self.v_bounds[0], theta1)  # Assumption 5.2
        if np.linalg.eigvalsh(self.Q).min() <= 0:
            raise ValueError("Assumption 5.3: Q^ must be positive definite on (x - p(θ), θ)")
        check_conditioning(self.Q, "Q^ on (x - p(θ), θ)")
        C = self.output_constant_jacobian
        if C is not None and C.shape == (self.plant.nx, self.plant.nx) and np.allclose(
                C, np.eye(self.plant.nx)):
            th = np.linspace(theta0, theta1, samples)
            out = self.plant.state_bounds.violation(self.path(th))
            if np.any(out > 0):
                k = int(np.argmax(out))
                raise ValueError(f"Assumption 5.1: the path leaves the state constraints at "
                                 f"θ = {th[k]:.4g} (by {out[k]:.3g})")

    @property
    def input_reference(self) -> np.ndarray:
        """ũ of the cost's u - ũ: ``u_offset``, or for an `InputDisturbanceModel` plant
        the input the model with its current d turns into ``u_offset`` (offset-free MPFC:
        the steady input moves with the disturbance, so the cost does not hold the plant
        off the path's end to keep u near a ũ the disturbance has moved)."""
        if isinstance(self.plant, InputDisturbanceModel):
            return self.plant.input_for(self.u_offset)
        return self.u_offset

    @property
    def nx(self):
        return self.plant.nx

    @property
    def nz(self):
        return self.timing.nz


class PathErrorResidual:
    """The residual r = (e, [e'], θ, u - ũ, v) of (5.11)/Remark 5.2 with its curvature.

    e = h(x) - p(θ) and e' = y' - p'(θ) θ' with y' = (∂h/∂x) f(x, u) (5.19). A linear
    output y = C x takes the fast path (e' = C f, its Jacobians C A, C B); any other
    smooth output uses the plant's `output_jacobian` and `output_rate`, and its curvature
    the second-order terms Σ λ_i ∂²h_i/∂x² and Σ μ_i ∂²y'_i/∂(x, u)² (generated for a
    `SymbolicPlantModel`). For a linear output the curvature of C f is left to the
    Gauss–Newton part: only the path's bending along θ is added.
    """

    def __init__(self, problem: MPFCProblem):
        self.pb = problem
        self.C = problem.output_constant_jacobian
        """C of a linear output y = C x, None for a nonlinear one."""
        self.ny = problem.plant.ny
        self.speed = problem.speed_reference
        """θ'_ref of the residual's θ entry θ' - θ'_ref(θ), or None (the entry is θ)."""
        self.posture = problem.posture
        self.size = (self.ny * (2 if problem.error_derivative else 1) + 1 + problem.plant.nu
                     + 1 + (0 if self.posture is None else self.posture.size))
        self.extension = 3 if problem.error_derivative else 2
        """Degree of the path's Taylor extension beyond its domain: the highest derivative
        the residual and its curvature use."""
        self._terminal_size = self.ny * (2 if problem.error_derivative else 1)  # ξ's
        self._terminal = None  # (x_N, (ũ, 0), ξ, ∂ξ/∂(x, z)): `remember_terminal`
        lo, hi = problem.path.domain
        self._ends = problem.path.derivatives(np.array([lo, hi]), self.extension)

    @property
    def _u_hold(self):
        """(ũ, v = 0): the input e' at the end of the horizon is evaluated with."""
        return np.r_[self.pb.input_reference, 0.0][None, :]

    def path_derivatives(self, theta, order):
        """p and its first ``order`` derivatives, extended beyond the domain by the Taylor
        polynomial of degree `extension` at the end it leaves (soft bounds let iterates step
        over): one polynomial whatever ``order``, so the merit's value, the residual the QP
        linearises and the terminal sets agree there."""
        path = self.pb.path
        lo, hi = path.domain
        P = path.derivatives(np.clip(theta, lo, hi), order)
        outside = (theta < lo) | (theta > hi)
        if np.any(outside):
            th = theta[outside]
            high = th > hi
            d = th - np.where(high, hi, lo)
            E = np.where(high[None, :, None], self._ends[:, 1:2], self._ends[:, 0:1])
            P = P.copy()
            for k in range(order + 1):
                P[k, outside] = sum(E[k + j] * (d ** j / math.factorial(j))[:, None]
                                    for j in range(self.extension + 1 - k))
        return P

    def output_terms(self, x, u, jacobians: bool):
        """(y, ∂y/∂x, y', ∂y'/∂x, ∂y'/∂u); y' and its Jacobians None without e' in the
        cost, the Jacobians None without ``jacobians``."""
        pl, C = self.pb.plant, self.C
        y = x @ C.T if C is not None else pl.h(x)
        Cx = None if not jacobians else (C if C is not None else pl.output_jacobian(x))
        if not self.pb.error_derivative:
            return y, Cx, None, None, None
        if not jacobians:
            y_dot = pl.f(x, u) @ C.T if C is not None else pl.output_rate(x, u)[0]
            return y, None, y_dot, None, None
        if C is None:
            return (y, Cx) + tuple(pl.output_rate(x, u))
        f, A, B = linearize(pl, x, u)  # f, A, B in one evaluation (one B(q)^-1)
        return y, Cx, f @ C.T, C @ A, C @ B

    def errors(self, xa, ua=None, order=1, terms=None):
        """e, (e'), and the path derivatives up to ``order`` + 1 (+ 2 with e').

        ``terms``: `output_terms` where the caller has them already.
        """
        pb, nx = self.pb, self.pb.nx
        x, z = xa[:, :nx], xa[:, nx:]
        P = self.path_derivatives(z[:, 0], order + (2 if pb.error_derivative else 1))
        if terms is None:
            u = None if ua is None else ua[:, :pb.plant.nu]
            terms = self.output_terms(x, u, False)
        e = terms[0] - P[0]
        if not pb.error_derivative:
            return e, None, P
        return e, terms[2] - P[1] * z[:, 1:2], P

    def _stack(self, xa, ua, e, e_dot, speed=None):
        nx, nu = self.pb.nx, self.pb.plant.nu
        parts = [e] + ([e_dot] if e_dot is not None else [])
        if self.speed is None:
            progress = xa[:, nx:nx + 1]
        else:
            if speed is None:
                speed = self.speed.derivatives(xa[:, nx], 0)
            progress = xa[:, nx + 1:nx + 2] - speed[0][:, None]
        parts += [progress, ua[:, :nu] - self.pb.input_reference, ua[:, nu:]]
        if self.posture is not None:
            parts.append(xa[:, :self.posture.size] - self.posture)
        return np.concatenate(parts, 1)

    def value(self, xa, ua, params):
        """r alone (the line search's merit function)."""
        e, e_dot, _ = self.errors(xa, ua, order=0)
        return self._stack(xa, ua, e, e_dot)

    def __call__(self, xa, ua, params):
        pb, nx, nz, ny = self.pb, self.pb.nx, self.pb.nz, self.ny
        nu = pb.plant.nu
        n = xa.shape[0]
        terms = self.output_terms(xa[:, :nx], ua[:, :nu], True)
        # One order more than needed here: `curvature` then finds p''' in the path's memo.
        e, e_dot, P = self.errors(xa, ua, order=1, terms=terms)
        speed = None if self.speed is None else self.speed.derivatives(xa[:, nx], 1)
        r = self._stack(xa, ua, e, e_dot, speed)
        rx = np.zeros((n, self.size, nx + nz))
        ru = np.zeros((n, self.size, nu + 1))
        rx[:, :ny, :nx] = terms[1]
        rx[:, :ny, nx] = -P[1]
        row = ny
        if e_dot is not None:
            rx[:, ny:2 * ny, :nx] = terms[3]
            rx[:, ny:2 * ny, nx] = -P[2] * xa[:, nx + 1:nx + 2]
            rx[:, ny:2 * ny, nx + 1] = -P[1]
            ru[:, ny:2 * ny, :nu] = terms[4]
            row = 2 * ny
        if speed is None:
            rx[:, row, nx] = 1.0
        else:  # θ' - θ'_ref(θ)
            rx[:, row, nx] = -speed[1]
            rx[:, row, nx + 1] = 1.0
        ru[:, row + 1:row + 2 + nu, :] = np.eye(nu + 1)
        if self.posture is not None:
            k = self.posture.size
            rx[:, row + 2 + nu:, :k] = np.eye(k)
        return r, rx, ru

    def curvature(self, xa, ua, params, lam):
        """sum_i lam_i Hess(r_i): in (θ, θ') -p'' for e, -p''' θ' and -p'' for e'; for a
        nonlinear output also the output's own second-order terms; -θ'_ref'' in (θ, θ) for the
        speed residual θ' - θ'_ref(θ)."""
        pb, nx, nz, ny = self.pb, self.pb.nx, self.pb.nz, self.ny
        n, nu = xa.shape[0], pb.plant.nu
        P = self.path_derivatives(xa[:, nx], 3 if pb.error_derivative else 2)
        Hxx = np.zeros((n, nx + nz, nx + nz))
        Hxu = np.zeros((n, nx + nz, nu + 1))
        Huu = np.zeros((n, nu + 1, nu + 1))
        Hxx[:, nx, nx] = -np.sum(lam[:, :ny] * P[2], axis=1)
        if pb.error_derivative:
            le = lam[:, ny:2 * ny]
            Hxx[:, nx, nx] -= np.sum(le * P[3], axis=1) * xa[:, nx + 1]
            cross = -np.sum(le * P[2], axis=1)
            Hxx[:, nx, nx + 1] = Hxx[:, nx + 1, nx] = cross
        if self.speed is not None:
            row = ny * (2 if pb.error_derivative else 1)
            Hxx[:, nx, nx] -= lam[:, row] * self.speed.derivatives(xa[:, nx], 2)[2]
        if self.C is None:
            x = xa[:, :nx]
            Hxx[:, :nx, :nx] = pb.plant.output_curvature(x, lam[:, :ny])
            if pb.error_derivative:
                Hw = pb.plant.output_rate_curvature(x, ua[:, :nu], lam[:, ny:2 * ny])
                Hxx[:, :nx, :nx] += Hw[:, :nx, :nx]
                Hxu[:, :nx, :nu] = Hw[:, :nx, nx:]
                Huu[:, :nu, :nu] = Hw[:, nx:, nx:]
        return Hxx, Hxu, Huu

    def terminal_error(self, xa):
        """(ξ, ∂ξ/∂(x, z)) at the end of the horizon: ξ = e, or (e, e') with e' in the cost,
        with the input held at ũ (v = 0); the row the SQP's stage evaluation left
        (`remember_terminal`) where it is that of xa and the current ũ, read once (the
        linearisation's own, not one of a model changed since, e.g. by its d)."""
        memo, u = self._terminal, self._u_hold
        self._terminal = None
        if memo is not None and np.array_equal(memo[0], xa) and np.array_equal(memo[1], u):
            return memo[2], memo[3]
        r, rx, _ = self(xa[None, :], u, None)
        return r[0, :self._terminal_size], rx[0, :self._terminal_size]

    def terminal_input(self):
        """(ũ, v = 0) as the input of the terminal node (`ResidualCost.terminal_input`)."""
        return self._u_hold[0]

    def remember_terminal(self, xa, r, rx):
        """Keep the residual's row at (xa, ũ, v = 0) for `terminal_error`
        (`ResidualCost.terminal_row`)."""
        m = self._terminal_size
        self._terminal = (xa.copy(), self._u_hold, r[:m].copy(), rx[:m].copy())

    def terminal_error_value(self, xa):
        """ξ alone (the merit function)."""
        e, e_dot, _ = self.errors(xa[None, :], self._u_hold, order=0)
        return np.concatenate([e[0]] + ([e_dot[0]] if e_dot is not None else []))


def _scale_bounds(pb: MPFCProblem, xb: Box, input_bounds: Box) -> tuple[Box, Box]:
    """The bounds the solver's default scales of (x, z), (u, v) come from (`solver_scales`):
    X, Z with θ on the path's domain [θ0, θ1] (whatever Z says), U × V. Where a bound gives
    no magnitude, the path does: a state that a linear output selects (y_j = x_i) from
    the path's extent max |p_j|, a periodic state from π, θ's derivatives z_{i+1} from
    L / T_p^i and v from L / T_p^nz (L = θ1 - θ0, one path length in one horizon)."""
    lo, hi = pb.path.domain
    length, T = hi - lo, pb.horizon
    x_lo, x_hi = xb.lower.copy(), xb.upper.copy()
    z_lo, z_hi = pb.z_bounds.lower.copy(), pb.z_bounds.upper.copy()
    z_lo[0], z_hi[0] = lo, hi
    typical = np.full(pb.nx, np.nan)
    typical[list(pb.periodic_states)] = np.pi
    C = pb.output_constant_jacobian
    if C is not None:
        extent = np.abs(pb.path(np.linspace(lo, hi, 201))).max(axis=0)
        for j, row in enumerate(C):
            i = np.flatnonzero(row)
            if i.size == 1 and extent[j] > 0:
                typical[i[0]] = extent[j] / abs(row[i[0]])
    u_lo, u_hi = input_bounds.lower.copy(), input_bounds.upper.copy()
    typical = np.r_[typical, length / T ** np.arange(pb.nz, dtype=float)]
    typical_v = length / T ** pb.nz
    lower, upper = np.r_[x_lo, z_lo], np.r_[x_hi, z_hi]
    none = Box(lower, upper).magnitude() <= 0
    fill = none & np.isfinite(typical)
    lower[fill], upper[fill] = -typical[fill], typical[fill]
    if Box(u_lo[-1:], u_hi[-1:]).magnitude()[0] <= 0:
        u_lo[-1], u_hi[-1] = -typical_v, typical_v
    return Box(lower, upper), Box(u_lo, u_hi)


def mpfc_ocp(pb: MPFCProblem, at_end: bool = False) -> tuple[OCP, PathErrorResidual]:
    """The discretised OCP (5.6)/(5.19) of an MPFC problem.

    ``at_end``: the OCP of a sample whose θ is at the path's end θ1 (`MPFC`, which starts
    it from θ = min(θ, θ1)): the zero terminal constraint (`ZeroTerminalConstraint`) is
    left out and θ's bounds [θ0, θ1] are hard at every node; every other set and cost is
    kept. θ then stays at θ1, so the problem is the set-point problem (2.3) of (p(θ1), ũ)
    with the MPFC's stage cost and the terminal set E = R^n, feasible from every plant
    state (see `MPFC`). A soft θ <= θ1 would not do there: a measurement ahead of p(θ1)
    lowers the path error of p(θ) extended beyond θ1 by more than the bound's penalty
    costs, and the plan takes θ past the end.
    """
    residual = PathErrorResidual(pb)
    W = np.zeros((residual.size, residual.size))
    nq, nr = pb.Q.shape[0], pb.Q.shape[0] + pb.R.shape[0]
    W[:nq, :nq], W[nq:nr, nq:nr] = pb.Q, pb.R
    if pb.posture is not None:
        W[nr:, nr:] = pb.posture_weight
    nx, nz = pb.nx, pb.nz
    sets = []
    m = residual._terminal_size
    if isinstance(pb.terminal, ZeroTerminalConstraint):
        if not at_end:
            sets.append(TerminalEquality(residual.terminal_error, m))
    elif isinstance(pb.terminal, EllipsoidTerminalRegion):
        sets.append(TerminalEllipsoid(residual.terminal_error, pb.terminal.P,
                                      pb.terminal.radius, residual.terminal_error_value))
        if pb.terminal.A_z is not None:
            A = np.zeros((len(pb.terminal.b_z), nx + nz))
            A[:, nx:] = pb.terminal.A_z
            sets.append(TerminalPolytope(A, pb.terminal.b_z))
    # (the terminal error from the stage's call where a set reads it)
    reads = any(isinstance(ts, (TerminalEquality, TerminalEllipsoid)) for ts in sets)
    fused = {"terminal_input": residual.terminal_input,
             "terminal_row": residual.remember_terminal} if reads else {}
    cost = ResidualCost(residual, residual.size, W, curvature=residual.curvature,
                        value=residual.value, **fused)
    terminal_cost = None
    if pb.end_penalty is not None:
        terminal_cost = pb.end_penalty.as_terminal_cost(nx, nx + nz)  # E(θ(T_p)), θ = z1
    pl = pb.plant
    xb = pb.state_bounds or pl.state_bounds
    z_lower, z_upper = pb.z_bounds.lower.copy(), pb.z_bounds.upper.copy()
    if pb.hard_path_state_bounds and nz > 1 and z_lower[1] >= 0.0 and not at_end:
        # With θ' >= 0 hard at the nodes (and, v held, between them) θ never decreases
        # along a prediction: θ >= θ(t_k) >= θ0 holds by itself and θ <= θ1 is needed at
        # the last node only. Fewer rows in every QP, the same OCP.
        A = np.zeros((1, nx + nz))
        A[0, nx] = 1.0
        sets.append(TerminalPolytope(A, [z_upper[0]]))
        z_lower[0], z_upper[0] = -np.inf, np.inf
    state_bounds = Box(np.r_[xb.lower, z_lower], np.r_[xb.upper, z_upper])
    input_bounds = Box(np.r_[pl.input_bounds.lower, pb.v_bounds[0]],
                       np.r_[pl.input_bounds.upper, pb.v_bounds[1]])
    ocp = OCP(dynamics=StackedDynamics(pl, pb.timing), **pb.discretisation(
                  *_scale_bounds(pb, xb, input_bounds),
                  tuple(pl.state_names) + tuple(pb.timing.state_names),
                  tuple(pl.input_names) + ("v",)),
              stage_cost=cost, input_bounds=input_bounds, state_bounds=state_bounds,
              soft_state_bounds=tuple([not pb.hard_state_bounds] * nx
                                      + [not (pb.hard_path_state_bounds or at_end)]
                                      + [not pb.hard_path_state_bounds] * (nz - 1)),
              terminal_cost=terminal_cost, terminal_sets=sets)
    return ocp, residual
