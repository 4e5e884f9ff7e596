"""Sequential quadratic programming for an `OCP`, with Clarabel as its only solver.

One `MathematicalProgram` holds the QP subproblem in the step variables
(dx_0..dx_N, du_0..du_{N-1}, slacks), scaled by the OCP's state and input scales.
It is built once; each iteration only updates coefficients and bounds of the
bindings kept at construction (`UpdateCoefficients`, `set_bounds`).

Hessian: Gauss–Newton 2h J^T W J of the residuals plus their curvature
2h sum_i (W r)_i Hess(r_i) where the description supplies it, each node's block
projected onto the PSD cone. Globalisation: backtracking line search on the exact
L1 merit function phi = J + rho * soft violation + mu * hard violation, with mu
raised above the QP multipliers (Nocedal & Wright, 18.3).

Termination: at the linearisation point w_k with the QP multipliers lambda_k,
the Lagrangian gradient is g - sum A_i^T lambda_i = -H d (the QP's stationarity);
w_k is accepted when ||H d||_inf / max(1, ||g||_inf) <= tolerance, the step and
the constraint violation are small. After a full small step, the KKT conditions are
first checked at the new point with the last QP's multipliers (stationarity of the
Lagrangian, complementarity, feasibility); if they hold, the point is accepted
without the QP whose step would vanish. The returned solution is that point; its
KKT residual is reported. A real-time iteration is the same code with one iteration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import (
    BoundingBoxConstraint,
    ClarabelSolver,
    LinearEqualityConstraint,
    LorentzConeConstraint,
    MathematicalProgram,
    SolutionResult,
    SolverOptions,
)

from .problem import OCP
from .sets import TerminalEllipsoid, TerminalEquality, TerminalPolytope
from .shooting import rk4, rk4_with_sensitivities

CLARABEL_DEFAULTS = {"iterative_refinement_reltol": 1e-10, "iterative_refinement_abstol": 1e-10}
"""Clarabel's iterative refinement of the KKT solves stops at 1e-10 instead of 1e-13 and
1e-12: enough for QPs solved to 1e-9, and 6 % less time per QP for the robot."""


@dataclass
class SQPOptions:
    """Settings of the SQP (all tolerances in the scaled variables)."""

    max_iterations: int = 100
    """Iteration limit; 1 gives a real-time iteration."""
    tolerance: float = 1e-6
    """Relative stationarity ||grad L||_inf / max(1, ||grad J||_inf) for convergence."""
    constraint_tolerance: float = 1e-7
    """Largest constraint violation (scaled) for convergence."""
    step_tolerance: float = 1e-4
    """Largest step (scaled) for convergence."""
    line_search: bool = True
    real_time_full_step: bool = True
    """A real-time iteration (one iteration) takes the full step, as the real-time
    iteration scheme does (Diehl, Bock, Schlöder 2005), and reports the objective and
    violation of its linearisation point; longer solves keep the line search."""
    armijo: float = 1e-4
    backtrack: float = 0.5
    min_step_length: float = 1e-6
    regularization: float = 1e-9
    """Added to the scaled Hessian's diagonal, keeps every QP strictly convex."""
    qp_tolerance: float = 1e-9
    qp_max_iterations: int = 200
    qp_options: dict = field(default_factory=dict)
    """Further Clarabel settings by name (e.g. {"iterative_refinement_max_iter": 2}); they
    override ``CLARABEL_DEFAULTS``."""
    hessian: str = "gauss_newton"
    """"gauss_newton": J^T W J plus the residuals' curvature (the default: cheapest, and
    the fewest iterations in the MPFC closed loops measured); "exact": also the curvature
    of the shooting and node constraints with the last QP's multipliers (central
    differences of the exact sensitivities, all nodes at once), for problems whose
    constraint curvature matters (see tests/ocp/test_ocp_description.py)."""
    elastic_penalty: float = 1e3
    """Initial weight of the terminal sets' elastic slacks; grows x10 while they are used."""
    elastic_penalty_max: float = 1e9

    def __post_init__(self):
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError("max_iterations must be a positive integer")
        for name in ("tolerance", "constraint_tolerance", "step_tolerance", "qp_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if self.hessian not in ("gauss_newton", "exact"):
            raise ValueError(f"hessian must be 'gauss_newton' or 'exact', got {self.hessian!r}")
        if not 0 < self.backtrack < 1 or not 0 < self.armijo < 0.5:
            raise ValueError("need 0 < backtrack < 1 and 0 < armijo < 0.5")


@dataclass
class OCPSolution:
    """States (N+1, nx), inputs (N, nu) and how they were obtained."""

    x: np.ndarray
    u: np.ndarray
    success: bool
    status: str
    iterations: int
    objective: float
    kkt_residual: float
    """max(relative stationarity, complementarity, constraint violation) at the returned
    point (the stationarity always at the last linearisation point; after a full-step
    real-time iteration also the objective and the violation)."""
    stationarity: float
    constraint_violation: float
    step_norm: float
    solve_time: float
    qp_time: float
    qp_iterations: int
    multipliers: dict = field(default_factory=dict)
    history: list = field(default_factory=list)
    """Per iteration: objective, stationarity, violation, step and step length."""


class SQPSolver:
    """SQP / real-time iteration for one `OCP` structure (built once)."""

    def __init__(self, ocp: OCP, options: SQPOptions | None = None):
        self.ocp = ocp
        self.options = options or SQPOptions()
        self._solver = ClarabelSolver()
        self._solver_options = SolverOptions()
        sid = self._solver.solver_id()
        tol = self.options.qp_tolerance
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
            self._solver_options.SetOption(sid, key, tol)
        self._solver_options.SetOption(sid, "max_iter", int(self.options.qp_max_iterations))
        for key, value in {**CLARABEL_DEFAULTS, **self.options.qp_options}.items():
            self._solver_options.SetOption(sid, key, value)
        self._build()

    # ------------------------------------------------------------------ structure
    def _build(self):
        o = self.ocp
        nx, nu, N = o.dynamics.nx, o.dynamics.nu, o.intervals
        self.nx, self.nu, self.N = nx, nu, N
        self.Dx, self.Du = o.state_scale, o.input_scale
        self._h = np.full(N, o.step)  # interval lengths of the current solve
        lo, up = o.state_bounds.lower, o.state_bounds.upper
        bounded = np.isfinite(lo) | np.isfinite(up)
        soft_mask = np.broadcast_to(np.asarray(o.soft_state_bounds, dtype=bool), (nx,))
        self._soft = np.flatnonzero(bounded & soft_mask)   # exact L1 penalty
        self._hard = np.flatnonzero(bounded & ~soft_mask)  # bounding box
        nsoft = N * self._soft.size
        self.n_s, self.n_q = (N + 1) * nx, N * nu
        nw = self.n_s + self.n_q + nsoft
        prog = MathematicalProgram()
        w = prog.NewContinuousVariables(nw, "w")
        self.prog, self.w = prog, w
        ds = w[: self.n_s].reshape(N + 1, nx)
        dq = w[self.n_s: self.n_s + self.n_q].reshape(N, nu)
        sigma = w[self.n_s + self.n_q:]
        self._ds, self._dq, self._sigma = ds, dq, sigma
        # The current A (and b of a cone) of every constraint binding that is not a box,
        # by id of the binding held here (for `_kkt_with`).
        self._A = {}

        # Costs: one quadratic per node block (x_k, u_k) and one on x_N.
        m = nx + nu
        self._stage_costs = [
            prog.AddQuadraticCost(np.eye(m), np.zeros(m), np.concatenate([ds[k], dq[k]]),
                                  is_convex=True)
            for k in range(N)
        ]
        self._terminal_cost = prog.AddQuadraticCost(np.eye(nx), np.zeros(nx), ds[N],
                                                    is_convex=True)
        # Multiple-shooting continuity, one sparse equality with a fixed pattern (6.x):
        #   A_k dx_k + B_k du_k - dx_{k+1} = -(Phi_k - x_{k+1})   (scaled rows)
        rows, cols = [], []
        for k in range(N):
            r = k * nx + np.arange(nx)
            rows.append(np.repeat(r, nx))
            cols.append(np.tile(k * nx + np.arange(nx), nx))
        for k in range(N):
            r = k * nx + np.arange(nx)
            rows.append(np.repeat(r, nu))
            cols.append(np.tile(self.n_s + k * nu + np.arange(nu), nx))
        rows.append(np.arange(N * nx))
        cols.append(nx + np.arange(N * nx))
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        self._dyn_perm = np.lexsort((rows, cols))
        pattern = sp.csc_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)),
                                shape=(N * nx, self.n_s + self.n_q))
        if not np.array_equal(pattern.data.astype(int) - 1, self._dyn_perm):
            raise AssertionError("continuity pattern has duplicate entries")
        self._dyn_csc = pattern  # refilled in place each iteration (Drake copies it)
        self._dyn = prog.AddLinearEqualityConstraint(
            self._dyn_matrix(np.zeros((N, nx, nx)), np.zeros((N, nx, nu))),
            np.zeros(N * nx), w[: self.n_s + self.n_q])
        self._init = prog.AddLinearEqualityConstraint(np.eye(nx), np.zeros(nx), ds[0])
        self._input_box = prog.AddBoundingBoxConstraint(
            np.full(self.n_q, -np.inf), np.full(self.n_q, np.inf), dq.reshape(-1))
        # State bounds at nodes 1..N (not at the measured node 0).
        b = self._soft
        self._state_box = self._soft_rows = None
        if b.size:
            nb = N * b.size
            E = sp.csc_matrix((np.ones(nb), (np.arange(nb), (np.arange(1, N + 1)[:, None] * nx
                                                               + b[None, :]).reshape(-1))),
                              shape=(nb, self.n_s))
            I = sp.identity(nb, format="csc")
            A = sp.vstack([sp.hstack([E, I]), sp.hstack([E, -I])]).tocsc()
            self._soft_rows = prog.AddLinearConstraint(
                A, np.full(2 * nb, -np.inf), np.full(2 * nb, np.inf),
                np.concatenate([w[: self.n_s], sigma]))
            self._A[id(self._soft_rows)] = A
            self._sigma_box = prog.AddBoundingBoxConstraint(0.0, np.inf, sigma)
            prog.AddLinearCost(np.full(nb, o.soft_penalty), 0.0, sigma)
        if self._hard.size:
            self._state_box = prog.AddBoundingBoxConstraint(
                np.full(N * self._hard.size, -np.inf), np.full(N * self._hard.size, np.inf),
                ds[1:, self._hard].reshape(-1))
        # Nonlinear node constraints: one linear constraint per description.
        self._node_constraints = []
        for c in o.constraints:
            nodes = np.arange(N) if c.nodes is None else np.asarray(c.nodes)
            vars_ = np.concatenate([np.concatenate([ds[k], dq[k]]) for k in nodes])
            M = nodes.size * c.size
            A = sp.csc_matrix((M, nodes.size * m))
            binding = prog.AddLinearConstraint(A, np.full(M, -np.inf), np.full(M, np.inf),
                                               vars_)
            self._A[id(binding)] = A
            self._node_constraints.append((c, nodes, binding))
        # Terminal sets on dx_N, elastic (Sl1QP): each row gets a slack e >= 0 with cost
        # rho_e * e, so a QP linearised far from the solution stays feasible; rho_e grows
        # while a slack is needed, and a point is accepted only if the set holds.
        self._terminal = []
        elastic_boxes = []
        for ts in o.terminal_sets:
            if isinstance(ts, TerminalEquality):
                e = prog.NewContinuousVariables(2 * ts.size, "e")
                A = np.hstack([np.zeros((ts.size, nx)), np.eye(ts.size), -np.eye(ts.size)])
                binding = prog.AddLinearEqualityConstraint(A, np.zeros(ts.size),
                                                           np.concatenate([ds[N], e]))
            elif isinstance(ts, TerminalEllipsoid):
                e = prog.NewContinuousVariables(1, "e")
                binding = prog.AddLorentzConeConstraint(
                    np.zeros((ts.size + 1, nx + 1)), np.r_[1.0, np.zeros(ts.size)],
                    np.concatenate([ds[N], e]))
            elif isinstance(ts, TerminalPolytope):
                e = prog.NewContinuousVariables(ts.b.size, "e")
                A = np.hstack([ts.A * self.Dx[None, :], -np.eye(ts.b.size)])
                binding = prog.AddLinearConstraint(A, np.full(ts.b.size, -np.inf), ts.b,
                                                   np.concatenate([ds[N], e]))
                self._A[id(binding)] = A
            else:
                raise TypeError(f"unknown terminal set {type(ts).__name__}")
            elastic_boxes.append(prog.AddBoundingBoxConstraint(0.0, np.inf, e))
            cost = prog.AddLinearCost(np.ones(e.size), 0.0, e)
            self._terminal.append((ts, binding, e, cost))
        # The elastic slacks follow w in the program's variables: one read of the solution.
        self._elastic = slice(nw, prog.num_vars())
        # Every constraint binding, whether the merit's hard part weights it (the elastic
        # and soft slacks' rows are priced by their costs), and its variables' indices;
        # the continuity rows first (their multipliers are duals[0]).
        rows = [(self._dyn, True), (self._init, False), (self._input_box, True)]
        if self._soft_rows is not None:
            rows += [(self._soft_rows, False), (self._sigma_box, False)]
        if self._state_box is not None:
            rows.append((self._state_box, True))
        rows += [(b, True) for *_, b in self._node_constraints]
        rows += [(b, True) for _, b, *_ in self._terminal]
        rows += [(b, False) for b in elastic_boxes]
        self._A[id(self._dyn)] = self._dyn_csc
        self._A[id(self._init)] = np.eye(nx)
        self._rows = []
        for binding, hard in rows:
            e = binding.evaluator()
            kind = ("box" if isinstance(e, BoundingBoxConstraint) else
                    "equality" if isinstance(e, LinearEqualityConstraint) else
                    "cone" if isinstance(e, LorentzConeConstraint) else "linear")
            self._rows.append((binding, kind, hard,
                               prog.FindDecisionVariableIndices(binding.variables())))
        if len(self._rows) != len(prog.GetAllConstraints()):
            raise AssertionError("a constraint of the QP is missing from its rows")

    def _dyn_matrix(self, At, Bt):
        """The continuity rows [A_k B_k -I] in their fixed sparsity pattern."""
        data = np.concatenate([At.reshape(-1), Bt.reshape(-1), -np.ones(self.N * self.nx)])
        self._dyn_csc.data[:] = data[self._dyn_perm]
        return self._dyn_csc

    # ------------------------------------------------------------------ evaluation
    def _stage(self, x, u, params, derivatives: bool):
        c = self.ocp.stage_cost
        if not derivatives:
            r = c.value(x, u, params)
            return float(np.sum(self._h[:, None] * r * (r @ c.weights.T))), None, None
        r, rx, ru = c.residual(x, u, params)
        Wr = r @ c.weights.T
        value = float(np.sum(self._h[:, None] * r * Wr))
        h = self._h[:, None, None]
        J = np.concatenate([rx, ru], axis=2)
        g = 2.0 * h[:, 0] * np.einsum("kri,kr->ki", J, Wr)
        H = 2.0 * h * (np.swapaxes(J, 1, 2) @ (c.weights @ J))
        if c.curvature is not None:
            Hxx, Hxu, Huu = c.curvature(x, u, params, Wr)
            C = np.concatenate([np.concatenate([Hxx, Hxu], 2),
                                np.concatenate([np.swapaxes(Hxu, 1, 2), Huu], 2)], 1)
            H = _project_psd(H + 2.0 * h * C)
        return value, g, H

    def _terminal_value(self, xN, derivatives: bool):
        tc = self.ocp.terminal_cost
        if tc is None:
            return 0.0, np.zeros(self.nx), np.zeros((self.nx, self.nx))
        v, g, H = tc.fun(xN)
        return float(v), np.asarray(g, float), _project_psd(np.asarray(H, float)[None])[0]

    def _violations(self, s, q, Phi, terminal=None):
        """(soft violation in scaled units, hard violation, max hard violation);
        ``terminal``: the terminal sets' violations at s[-1] where already known."""
        o = self.ocp
        dyn = np.abs((Phi - s[1:]) / self.Dx)
        hard = [dyn.reshape(-1)]
        ib = o.input_bounds
        hard.append((np.maximum(ib.lower - q, 0) + np.maximum(q - ib.upper, 0)).reshape(-1)
                    / np.tile(self.Du, self.N))
        def box_violation(b):
            lo, up, xs = o.state_bounds.lower[b], o.state_bounds.upper[b], s[1:, b]
            return (np.maximum(lo - xs, 0) + np.maximum(xs - up, 0)) / self.Dx[b]

        soft = float(np.sum(box_violation(self._soft)))
        hard.append(box_violation(self._hard).reshape(-1))
        for c, nodes, _ in self._node_constraints:
            val = c.fun(s[nodes], q[nodes])[0]
            hard.append((np.maximum(c.lower - val, 0) + np.maximum(val - c.upper, 0)).reshape(-1))
        if terminal is None:
            terminal = [np.abs(ts.fun(s[-1])[0]) if isinstance(ts, TerminalEquality)
                        else np.atleast_1d(ts.violation(s[-1])) for ts, *_ in self._terminal]
        hard = np.concatenate(hard + list(terminal))
        return soft, float(np.sum(hard)), float(np.max(hard, initial=0.0))

    def _merit(self, s, q, params, mu, parts: bool = False):
        """phi = J + rho * soft violation + mu * hard violation
        (and J + rho soft, the hard violation, its largest entry)."""
        Phi = rk4(self.ocp.dynamics, s[:-1], q, self._h, self.ocp.substeps)
        J = self._stage(s[:-1], q, params, False)[0] + self._terminal_value(s[-1], False)[0]
        soft, hard, hard_max = self._violations(s, q, Phi)
        J += self.ocp.soft_penalty * soft
        return (J + mu * hard, J, hard, hard_max) if parts else J + mu * hard

    # ------------------------------------------------------------------ QP update
    def _linearize(self, x0, s, q, params):
        """Set the QP up at (s, q); the OCP there: (J + rho soft violation, soft violation,
        hard violation, its largest entry), the line search's merit function in parts."""
        Phi, J, terminal = self._update_qp(x0, s, q, params)
        soft, hard, viol = self._violations(s, q, Phi, terminal)
        return J + self.ocp.soft_penalty * soft, soft, hard, viol

    def _update_qp(self, x0, s, q, params):
        o, nx, nu = self.ocp, self.nx, self.nu
        Dx, Du = self.Dx, self.Du
        Phi, A, B = rk4_with_sensitivities(o.dynamics, s[:-1], q, self._h, o.substeps)
        J, g, H = self._stage(s[:-1], q, params, True)
        JN, gN, HN = self._terminal_value(s[-1], True)
        D = np.concatenate([Dx, Du])
        if self.options.hessian == "exact" and np.any(self._lam_dyn):
            H = _project_psd(H + self._lagrangian_curvature(s[:-1], q, D))
        reg = self.options.regularization
        Hs = H * D[None, :, None] * D[None, None, :] + reg * np.eye(nx + nu)
        gs = g * D
        for k, binding in enumerate(self._stage_costs):
            binding.evaluator().UpdateCoefficients(Hs[k], gs[k], 0.0, True)
        HNs = HN * Dx[:, None] * Dx[None, :] + reg * np.eye(nx)
        self._terminal_cost.evaluator().UpdateCoefficients(HNs, gN * Dx, 0.0, True)
        self._hessian = (Hs, HNs)
        self._gradient = (gs, gN * Dx)
        At = A * (Dx[None, None, :] / Dx[None, :, None])
        Bt = B * (Du[None, None, :] / Dx[None, :, None])
        defect = (Phi - s[1:]) / Dx
        self._dyn.evaluator().UpdateCoefficients(self._dyn_matrix(At, Bt), -defect.reshape(-1))
        self._init.evaluator().UpdateCoefficients(np.eye(nx), (x0 - s[0]) / Dx)
        ib = o.input_bounds
        self._input_box.evaluator().set_bounds(((ib.lower - q) / Du).reshape(-1),
                                               ((ib.upper - q) / Du).reshape(-1))
        def box_bounds(b):
            return (((o.state_bounds.lower[b] - s[1:, b]) / Dx[b]).reshape(-1),
                    ((o.state_bounds.upper[b] - s[1:, b]) / Dx[b]).reshape(-1))

        if self._soft_rows is not None:
            lo, up = box_bounds(self._soft)
            inf = np.full(lo.size, np.inf)
            self._soft_rows.evaluator().set_bounds(np.r_[lo, -inf], np.r_[inf, up])
        if self._state_box is not None:
            self._state_box.evaluator().set_bounds(*box_bounds(self._hard))
        for c, nodes, binding in self._node_constraints:
            val, cx, cu = c.fun(s[nodes], q[nodes])
            blocks = np.concatenate([cx * Dx[None, None, :], cu * Du[None, None, :]], axis=2)
            A = self._A[id(binding)] = sp.block_diag([sp.csc_matrix(b) for b in blocks],
                                                     format="csc")
            binding.evaluator().UpdateCoefficients(
                A, (c.lower[None, :] - val).reshape(-1), (c.upper[None, :] - val).reshape(-1))
        terminal = []  # the sets' violations at s[-1], for `_violations`
        for ts, binding, e, cost in self._terminal:
            cost.evaluator().UpdateCoefficients(np.full(e.size, self._rho_e), 0.0)
            if isinstance(ts, TerminalEquality):
                gv, G = ts.fun(s[-1])
                A = self._A[id(binding)] = np.hstack([G * Dx[None, :], np.eye(ts.size),
                                                      -np.eye(ts.size)])
                binding.evaluator().UpdateCoefficients(A, -np.asarray(gv))
                terminal.append(np.abs(np.asarray(gv, dtype=float)).reshape(-1))
            elif isinstance(ts, TerminalEllipsoid):
                r, R = ts.fun(s[-1])
                Aq = np.zeros((ts.size + 1, nx + 1))
                Aq[0, nx] = 1.0
                Aq[1:, :nx] = ts.L @ R * Dx[None, :]
                Lr = ts.L @ r
                self._A[id(binding)] = Aq, np.r_[ts.radius, Lr]
                binding.evaluator().UpdateCoefficients(*self._A[id(binding)])
                terminal.append(np.atleast_1d(max(float(np.linalg.norm(Lr)) - ts.radius, 0.0)))
            else:
                binding.evaluator().set_bounds(np.full(ts.b.size, -np.inf),
                                               ts.b - ts.A @ s[-1])
                terminal.append(np.atleast_1d(ts.violation(s[-1])))
        return Phi, J + JN, terminal

    def _constraint_curvature(self, jacobians, x, u, mult, D, rel: float = 1e-5):
        """-d/dw (C_x^T nu, C_u^T nu): the Hessian of -nu^T c(x, u) per node (M, m, m).

        ``jacobians(x, u)`` -> (C_x (M', r, nx), C_u (M', r, nu)) of constraint rows c
        with multipliers ``mult`` (M, r) in Drake's convention (L = J - nu^T c).
        Central differences of the exact Jacobians, step rel * scale per variable; all
        2 m perturbed copies of all M nodes in one vectorised call.
        """
        M, nx = x.shape[0], self.nx
        m = nx + self.nu
        w = np.concatenate([x, u], axis=1)
        steps = rel * D
        pert = np.concatenate([np.eye(m), -np.eye(m)]) * steps           # (2m, m)
        wp = (w[None, :, :] + pert[:, None, :]).reshape(-1, m)           # (2m M, m)
        Cx, Cu = jacobians(wp[:, :nx], wp[:, nx:])
        nu_rep = np.tile(mult, (2 * m, 1))
        G = np.concatenate([np.einsum("kij,ki->kj", Cx, nu_rep),
                            np.einsum("kij,ki->kj", Cu, nu_rep)], axis=1).reshape(2 * m, M, m)
        dG = (G[:m] - G[m:]) / (2.0 * steps[:, None, None])             # (m_j, M, m_i)
        Hc = -np.transpose(dG, (1, 2, 0))
        return 0.5 * (Hc + np.swapaxes(Hc, 1, 2))

    def _lagrangian_curvature(self, x, u, D):
        """Curvature of the shooting rows (Phi - x_{k+1}) / D_x and of the node
        constraints, weighted by the last QP's multipliers (Newton-type SQP)."""
        o = self.ocp
        h = np.tile(self._h, 2 * (self.nx + self.nu))  # the perturbed copies' intervals

        def shooting(xp, up):
            _, A, B = rk4_with_sensitivities(o.dynamics, xp, up, h, o.substeps)
            return A, B

        H = self._constraint_curvature(shooting, x, u, self._lam_dyn / self.Dx, D)
        for (c, nodes, _), nu in zip(self._node_constraints, self._lam_nodes):
            if np.any(nu):
                H[nodes] += self._constraint_curvature(
                    lambda xp, up: c.fun(xp, up)[1:], x[nodes], u[nodes], nu, D)
        return H

    def _dual_bound(self, duals):
        """Largest multiplier of the QP's hard constraints (for the merit's mu)."""
        return max((float(np.max(np.abs(lam), initial=0.0))
                    for (_, _, hard, _), lam in zip(self._rows, duals) if hard), default=0.0)

    def _duals(self, result) -> list:
        """The QP's multipliers, one array per entry of ``self._rows``."""
        return [result.GetDualSolution(binding) for binding, *_ in self._rows]

    def _kkt_with(self, duals) -> tuple[float, float]:
        """(stationarity, complementarity) of the OCP at the current linearisation point
        with the multipliers ``duals`` of an earlier QP; both relative to
        max(1, ||grad J||_inf) like the QP-based measure.

        Stationarity: ||grad J - sum_i A_i^T lambda_i||_inf over w (the gradient of the
        current QP's Lagrangian at d = 0, Drake's convention L = J - lambda^T (A w + b)).
        Complementarity: sum_i |lambda_i| times the distance of row i (0 at d = 0) to the
        bound its multiplier's sign says is active; lambda^T b for the cone.
        """
        gs, gN = self._gradient
        nx, n_s, n_q = self.nx, self.n_s, self.n_q
        grad = np.zeros(self.prog.num_vars())
        grad[: n_s - nx] = gs[:, :nx].reshape(-1)
        grad[n_s - nx: n_s] = gN
        grad[n_s: n_s + n_q] = gs[:, nx:].reshape(-1)
        grad[n_s + n_q: self.w.size] = self.ocp.soft_penalty
        comp = 0.0
        for (binding, kind, _, idx), lam in zip(self._rows, duals):
            if kind == "cone":  # A w + b in K, lambda in the dual cone
                A, b = self._A[id(binding)]
                grad[idx] -= A.T @ lam
                comp += abs(float(lam @ b))
                continue
            grad[idx] -= lam if kind == "box" else self._A[id(binding)].T @ lam
            if kind != "equality":  # Drake: lambda > 0 at the lower bound, < 0 at the upper
                e = binding.evaluator()
                pos, neg = lam > 0, lam < 0
                comp -= float(lam[pos] @ e.lower_bound()[pos] + lam[neg] @ e.upper_bound()[neg])
        gnorm = max(np.abs(gs).max(initial=0.0), np.abs(gN).max(initial=0.0), 1.0)
        return float(np.abs(grad[: self.w.size]).max(initial=0.0)) / gnorm, abs(comp) / gnorm

    def stationarity_from_duals(self, result) -> np.ndarray:
        """grad J - sum_i A_i^T lambda_i of the last QP at its linearisation point.

        Drake's convention: L = f - lambda^T (A w (+ b)); at the QP's solution this
        equals -H d (used by the tests to check the reported KKT residual).
        """
        prog = self.prog
        grad = np.zeros(prog.num_vars())
        for cost in prog.GetAllCosts():
            idx = prog.FindDecisionVariableIndices(cost.variables())
            e = cost.evaluator()
            grad[idx] += e.b() if hasattr(e, "Q") else e.a()
        for c in prog.GetAllConstraints():
            idx = prog.FindDecisionVariableIndices(c.variables())
            e = c.evaluator()
            lam = result.GetDualSolution(c)
            if hasattr(e, "GetDenseA"):
                A = e.GetDenseA()
            elif hasattr(e, "A"):  # a cone A w + b; its dual lies in the dual cone
                A = e.A().toarray()
            else:
                A = np.eye(len(idx))
            grad[idx] -= A.T @ lam
        return grad

    # ------------------------------------------------------------------ solve
    def solve(self, x0, x_guess=None, u_guess=None, params=None,
              max_iterations: int | None = None, steps=None) -> OCPSolution:
        """Solve from the measured state x0, warm-started at (x_guess, u_guess).

        ``steps``: the N interval lengths (default all h = T_p / N), e.g. a grid fixed
        in time whose first interval ends at the next grid instant.
        """
        o, N, nx, nu = self.ocp, self.N, self.nx, self.nu
        opts = self.options
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != nx or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {nx} finite numbers, got {x0}")
        self._h = np.full(N, o.step) if steps is None else np.array(steps, dtype=float)
        if self._h.shape != (N,) or not np.all(np.isfinite(self._h)) or np.any(self._h <= 0):
            raise ValueError(f"steps must be {N} positive interval lengths")
        q = (np.tile(o.input_bounds.clip(np.zeros(nu)), (N, 1)) if u_guess is None
             else np.array(u_guess, dtype=float).reshape(N, nu))
        q = o.input_bounds.clip(q)
        s = (np.tile(x0, (N + 1, 1)) if x_guess is None
             else np.array(x_guess, dtype=float).reshape(N + 1, nx))
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(q))):
            raise ValueError("initial guess must be finite")
        if o.n_params:
            params = np.asarray(params, dtype=float).reshape(N, o.n_params)
        iters = max_iterations or opts.max_iterations
        line_search = opts.line_search and not (iters == 1 and opts.real_time_full_step)
        # Multipliers serve what follows a step: the line search, the KKT check, the exact
        # Hessian; a real-time iteration needs none of them.
        read_duals = line_search or iters > 1 or opts.hessian == "exact"
        t_start = time.perf_counter()
        qp_time, qp_iters, mu = 0.0, 0, 0.0
        status, success = "max_iterations", False
        stat = viol = step = np.inf
        comp = 0.0
        objective = np.nan
        self._rho_e = opts.elastic_penalty
        filter_ = []  # (violation, objective) pairs the iterates must improve on
        self._lam_dyn = np.zeros((N, nx))  # the first iteration is Gauss–Newton
        self._lam_nodes = [np.zeros((len(nodes), c.size)) for c, nodes, _ in
                           self._node_constraints]
        history = []
        result = None
        it = 0
        at_trial = None  # (J + rho soft, largest violation) at the current (s, q)
        last_alpha = 1.0
        full_step, duals = False, None  # whether the last iteration took its whole small
        # QP step, and that QP's multipliers
        point = None  # (J + rho soft, soft, hard, largest violation) where the QP is set up
        for it in range(1, iters + 1):
            if point is None:
                point = self._linearize(x0, s, q, params)
            objective, soft, hard, viol = point
            at_trial = None
            if full_step:
                # The KKT conditions at the new point with the last QP's multipliers: when
                # they hold, the QP here (whose step would vanish) need not be solved.
                stat_k, comp_k = self._kkt_with(duals)
                if max(stat_k, comp_k) <= opts.tolerance and viol <= opts.constraint_tolerance:
                    stat, comp = stat_k, comp_k
                    status, success = "converged", True
                    it -= 1  # QPs solved
                    break
            t0 = time.perf_counter()
            result = self._solver.Solve(self.prog, None, self._solver_options)
            qp_time += time.perf_counter() - t0
            qp_iters += int(result.get_solver_details().iterations)
            if not result.is_success():
                # The terminal sets are elastic: an infeasible QP has inconsistent hard
                # constraints (e.g. a state bound out of reach of the input bounds).
                code = result.get_solution_result()
                status = ("qp_infeasible" if code in (SolutionResult.kInfeasibleConstraints,
                                                      SolutionResult.kInfeasibleOrUnbounded)
                          else f"qp_failed ({code.name})")
                break
            solution = result.get_x_val()
            d = solution[: self.w.size]
            duals = self._duals(result) if read_duals else None
            if opts.hessian == "exact":  # the next iteration's constraint curvature
                self._lam_dyn = duals[0].reshape(N, nx)
                self._lam_nodes = [result.GetDualSolution(b).reshape(len(nodes), c.size)
                                   for c, nodes, b in self._node_constraints]
            dss = d[: self.n_s].reshape(N + 1, nx)
            dqs = d[self.n_s: self.n_s + self.n_q].reshape(N, nu)
            Hs, HNs = self._hessian
            gs, gNs = self._gradient
            z = np.concatenate([dss[:-1], dqs], axis=1)
            Hd = max(np.abs(np.einsum("kij,kj->ki", Hs, z)).max(initial=0.0),
                     np.abs(HNs @ dss[-1]).max(initial=0.0))
            gnorm = max(np.abs(gs).max(initial=0.0), np.abs(gNs).max(initial=0.0), 1.0)
            stat = float(Hd) / gnorm
            step = float(np.abs(d[: self.n_s + self.n_q]).max(initial=0.0))
            elastic = float(np.sum(solution[self._elastic]))
            if stat <= opts.tolerance and step <= opts.step_tolerance:
                if viol <= opts.constraint_tolerance:
                    status, success = "converged", True
                    break
                if self._rho_e >= opts.elastic_penalty_max:
                    status = "infeasible"  # a stationary point of the violation
                    break
                # Stationary but infeasible: a full step at a higher elastic weight.
                self._rho_e = min(10.0 * self._rho_e, opts.elastic_penalty_max)
                s, q = s + dss * self.Dx, q + dqs * self.Du
                point, full_step = None, False
                continue
            if elastic > opts.constraint_tolerance:
                self._rho_e = min(10.0 * self._rho_e, opts.elastic_penalty_max)
            ds, dq = dss * self.Dx, dqs * self.Du
            alpha = 1.0
            point = None
            if line_search:
                mu = max(mu, 1.5 * self._dual_bound(duals) + 1e-8)
                phi0 = objective + mu * hard
                sig = d[self.n_s + self.n_q:]
                grad_dir = float(np.sum(gs * z) + gNs @ dss[-1])
                dphi = (grad_dir + o.soft_penalty * (float(np.sum(sig)) - soft)
                        + mu * (elastic - hard))
                dphi = min(dphi, 0.0)
                noise = 1e-13 * max(1.0, abs(phi0))  # merit changes below rounding
                trial_point = None
                while True:
                    # The full step, after a full step: the next QP set up there, kept if
                    # taken (where steps were cut, a trial costs only the merit function).
                    if alpha == 1.0 and last_alpha == 1.0:
                        trial_point = self._linearize(x0, s + ds, q + dq, params)
                        J_t, _, h_t, vmax_t = trial_point
                        trial = J_t + mu * h_t
                    else:
                        trial, J_t, h_t, vmax_t = self._merit(s + alpha * ds, q + alpha * dq,
                                                              params, mu, parts=True)
                    if trial <= phi0 + opts.armijo * alpha * dphi + noise or (
                            alpha <= opts.min_step_length):
                        break
                    # Filter acceptance (Wächter & Biegler 2006): progress in the objective
                    # or in the violation against every stored pair, which avoids the
                    # short steps of the Maratos effect near a solution.
                    if all(h_t <= (1 - 1e-5) * hf or J_t <= Jf - 1e-5 * hf
                           for hf, Jf in filter_ + [(hard, objective)]):
                        if J_t > objective - 1e-5 * hard:
                            filter_.append((hard, objective))
                        break
                    alpha *= opts.backtrack
                if alpha == 1.0 and trial_point is not None:
                    point = trial_point
                last_alpha = alpha
            history.append({"objective": objective, "stationarity": stat, "violation": viol,
                            "step": step, "alpha": alpha, "mu": mu, "rho_e": self._rho_e})
            s, q = s + alpha * ds, q + alpha * dq
            full_step = alpha == 1.0 and step <= opts.step_tolerance
            if line_search:
                at_trial = (J_t, vmax_t)
            if line_search and alpha <= opts.min_step_length:
                # No decrease of the merit within rounding: a KKT point if the residuals say so.
                if viol <= opts.constraint_tolerance and stat <= opts.tolerance:
                    status, success = "converged", True
                elif viol > opts.constraint_tolerance and self._rho_e < opts.elastic_penalty_max:
                    self._rho_e = min(10.0 * self._rho_e, opts.elastic_penalty_max)
                    continue  # retry with the terminal sets weighted higher
                elif stat <= opts.tolerance:
                    status = "infeasible"  # stationary for the elastic problem
                else:
                    status = "line_search_failed"
                break
        if result is not None and it == iters and status == "max_iterations":
            # Objective and violation at the returned point: the line search's last trial,
            # else evaluated here; a full-step real-time iteration keeps those of its
            # linearisation point (as its stationarity).
            if at_trial is not None:
                objective, viol = at_trial
            elif line_search or iters > 1:
                objective, viol = self._merit(s, q, params, 0.0, parts=True)[1::2]
        multipliers = {}
        if result is not None and result.is_success():
            lam = duals[0] if duals is not None else result.GetDualSolution(self._dyn)
            multipliers["dynamics"] = lam.reshape(N, nx)
        self._last_result = result
        q = o.input_bounds.clip(q)  # the QP's steps keep the box up to rounding (1e-15)
        return OCPSolution(
            x=s, u=q, success=success, status=status, iterations=it, objective=float(objective),
            kkt_residual=float(max(stat, comp, viol)), stationarity=float(stat),
            constraint_violation=float(viol), step_norm=float(step),
            solve_time=time.perf_counter() - t_start, qp_time=qp_time, qp_iterations=qp_iters,
            multipliers=multipliers, history=history)


def _project_psd(H, floor: float = 0.0):
    """Symmetrise a stack of matrices and clip their eigenvalues at ``floor``."""
    H = 0.5 * (H + np.swapaxes(H, -1, -2))
    lam, V = np.linalg.eigh(H)
    if lam.min(initial=0.0) >= floor:
        return H
    return (V * np.maximum(lam, floor)[..., None, :]) @ np.swapaxes(V, -1, -2)
