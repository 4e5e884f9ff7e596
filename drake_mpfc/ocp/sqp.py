"""Sequential quadratic programming for an `OCP`, with Clarabel as its only solver.

The QP subproblem (`QPSubproblem`) is one `MathematicalProgram` in the scaled step
variables, built once; each iteration updates its coefficients.

Hessian (`Hessian`): Gauss–Newton 2h J^T W J of the residuals plus their curvature
2h sum_i (W r)_i Hess(r_i) where the description supplies it, each node's block
projected onto the PSD cone; optionally also the curvature of the shooting and node
constraints with the last multipliers. Globalisation: backtracking line search on the
exact L1 merit function phi = J + rho * soft violation + mu * hard violation, with mu
raised above the QP multipliers (Nocedal & Wright, 18.3), and a filter acceptance. A
short full step between points feasible to tolerance that leaves J no worse within
rounding is taken (once in a row) where the merit cannot resolve it: mu times the
QP's feasibility noise then outweighs J's change.

Termination: at the linearisation point w_k with the QP multipliers lambda_k,
the Lagrangian gradient is g - sum A_i^T lambda_i = -H d (the QP's stationarity);
w_k is accepted when ||H d||_inf / max(1, ||g||_inf) <= tolerance, the step and
the constraint violation are small. After a full small step, the KKT conditions are
first checked at the new point with the last QP's multipliers (stationarity of the
Lagrangian, complementarity, feasibility); if they hold, the point is accepted
without the QP whose step would vanish. The returned solution is that point; its
KKT residual is reported. A real-time iteration is the same code with one iteration.

Outcomes are typed (`SQPStatus`): ``converged`` means the KKT conditions of the
(penalised) OCP hold to tolerance; ``success`` means converged with every soft bound
held as well. A solve stopped by its iteration limit is neither.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.solvers import ClarabelSolver, SolutionResult, SolverOptions

from .options import CLARABEL_DEFAULTS, Hessian, SQPOptions, SQPStatus, check_time_limit
from .problem import OCP
from .qp import NonFiniteQPDataError, QPSubproblem, check_finite
from .sets import TerminalEquality
from .shooting import rk4, rk4_with_sensitivities

_now = time.perf_counter
"""The clock of the solves' times and time limits."""

STALLED_MOVE = 1e-12
"""A step the line search cut back until it moves no scaled variable by more than this is
no progress: the solve goes where a failed line search goes
(`SQPSolver._after_short_step`). The robot's SQP (tolerance 1e-8) at its path's end took
62 iterations in 0.9 s of QP steps 5e-11 cut to lengths ~1e-6, its stationarity 1.2e-8
throughout, and ended with a failed line search all the same. Full steps, however short,
are Newton steps and stay (the last ones of a solve to a tight tolerance)."""


@dataclass
class OCPSolution:
    """States (N+1, nx), inputs (N, nu) and how they were obtained."""

    x: np.ndarray
    u: np.ndarray
    status: SQPStatus
    iterations: int
    """QPs solved."""
    objective: float
    kkt_residual: float
    """max(relative stationarity, complementarity, constraint violation) at the returned
    point (the stationarity always at the last linearisation point; after a full-step
    real-time iteration also the objective and the violation)."""
    stationarity: float
    constraint_violation: float
    """Largest violation of the hard constraints (scaled), terminal sets included."""
    soft_violation: float
    """Largest violation of the soft state bounds (scaled, relative to the state's scale)
    at the returned point. Not part of ``constraint_violation`` or ``kkt_residual``: a
    soft bound is a penalty, and a KKT point of the penalised OCP may miss it (an
    unreachable bound); ``success`` asks for it to hold, ``message`` says where not."""
    step_norm: float
    solve_time: float
    qp_time: float
    qp_iterations: int
    message: str = ""
    """The status, with details where there are any (e.g. Clarabel's code)."""
    multipliers: dict = field(default_factory=dict)
    """The continuity rows' QP multipliers ("dynamics", (N, nx)) where the solve read the
    QP's duals; a real-time iteration reads none (60 µs of Drake's per sample)."""
    history: list = field(default_factory=list)
    """Per iteration: objective, stationarity, violation, step and step length."""
    tolerance: float = 1e-7
    """The constraint tolerance the soft bounds are held to for ``success``."""
    soft_miss: float = 0.0
    """The same largest violation in the state's own units (0 where every soft bound
    holds)."""

    @property
    def converged(self) -> bool:
        """The KKT conditions of the (penalised) OCP hold to tolerance."""
        return self.status is SQPStatus.CONVERGED

    @property
    def success(self) -> bool:
        """Converged, and every soft state bound holds to the constraint tolerance."""
        return self.converged and self.soft_violation <= self.tolerance


@dataclass
class _Solve:
    """The state of one solve: iterate, penalty weights, filter, multipliers, counters."""

    x0: np.ndarray
    s: np.ndarray
    q: np.ndarray
    params: np.ndarray | None
    p_end: np.ndarray | None
    h: np.ndarray
    limit: int
    line_search: bool
    read_duals: bool
    rho_e: float
    lam_dyn: np.ndarray
    lam_nodes: list
    mu: float = 0.0
    filter: list = field(default_factory=list)
    """(violation, objective) pairs the iterates must improve on."""
    history: list = field(default_factory=list)
    point: tuple | None = None
    """(J + rho soft, soft, hard, largest violation) where the QP is set up."""
    at_trial: tuple | None = None
    """(J + rho soft, largest violation) at (s, q) after a line search."""
    last_alpha: float = 1.0
    full_step: bool = False
    """The last iteration took its whole, small QP step."""
    unresolved: bool = False
    """The last step was taken whole below the merit's resolution (`_line_search`)."""
    duals: list | None = None
    result: object = None
    status: SQPStatus = SQPStatus.MAX_ITERATIONS
    message: str = ""
    iterations: int = 0
    objective: float = np.nan
    stat: float = np.inf
    comp: float = 0.0
    viol: float = np.inf
    step: float = np.inf
    qp_time: float = 0.0
    qp_iterations: int = 0
    boost: float = 0.0
    """Regularisation added for the rest of the solve after a numerical QP failure or a
    failed line search (`SQPOptions.retry_regularization`)."""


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
        self.qp = QPSubproblem(ocp, self.options.bound_screening,
                               self.options.bound_screening_floor, self.options.condensing,
                               self.options.active_set)
        self.nx, self.nu, self.N = self.qp.nx, self.qp.nu, self.qp.N
        self.Dx, self.Du = self.qp.Dx, self.qp.Du
        # The scalings of the linearisation, made once: D (x, u) and D D^T of a node block.
        self._D = np.concatenate([self.Dx, self.Du])
        self._DD = self._D[:, None] * self._D[None, :]
        self._Du_rows = np.tile(self.Du, self.N)
        self._project_nodes = _NodeProjection()

    # ------------------------------------------------------------------ solve
    def solve(self, x0, x_guess=None, u_guess=None, params=None,
              max_iterations: int | None = None, steps=None,
              terminal_params=None, time_limit: float | None = None) -> OCPSolution:
        """Solve from the measured state x0, warm-started at (x_guess, u_guess).

        ``params``: the node parameters (N, n_params); ``terminal_params``: those of the
        terminal sets and cost (n_terminal_params,). ``steps``: the N interval lengths
        (default all h = T_p / N), e.g. a grid fixed in time whose first interval ends
        at the next grid instant. ``max_iterations`` and ``time_limit`` [s] (inf: none)
        replace the options' for this solve.
        """
        st = self._start(x0, x_guess, u_guess, params, max_iterations, steps, terminal_params)
        t_start = _now()
        self._run(st, t_start, time_limit)
        return self._finish(st, _now() - t_start)

    def _run(self, st: _Solve, started: float, time_limit: float | None = None,
             linearisation: float = 0.0) -> None:
        """Iterate until the solve ends: converged, failed, at its iteration limit or out
        of its time (``time_limit`` [s] from ``started``, default the options').
        ``linearisation`` [s]: the time of a first linearisation made before (a prepared
        solve's), which the later iterations make inside, counted into their estimate."""
        budget = check_time_limit(self.options.time_limit if time_limit is None
                                  else time_limit)
        longest, extra = 0.0, linearisation
        while st.iterations < st.limit:
            if budget is not None and st.result is not None:
                spent = _now() - started
                if spent + longest > budget:
                    st.status = SQPStatus.TIME_LIMIT
                    st.message = (f"time_limit ({1e3 * spent:.3g} ms of {1e3 * budget:.3g} "
                                  f"spent after {st.iterations} iterations)")
                    break
            t_iteration = _now()
            st.iterations += 1
            try:
                if self._iterate(st):
                    break
            except NonFiniteQPDataError as err:
                st.status, st.message = SQPStatus.NON_FINITE, f"non_finite: {err}"
                st.iterations -= 1  # no QP solved in this iteration
                break
            longest, extra = max(longest, _now() - t_iteration + extra), 0.0

    def _start(self, x0, x_guess, u_guess, params, max_iterations, steps, p_end) -> _Solve:
        o, N, nx, nu, opts = self.ocp, self.N, self.nx, self.nu, self.options
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != nx or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {nx} finite numbers, got {x0}")
        h = np.full(N, o.step) if steps is None else np.array(steps, dtype=float)
        if h.shape != (N,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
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
        if o.n_terminal_params:
            p_end = np.asarray(p_end, dtype=float).reshape(o.n_terminal_params)
            if not np.all(np.isfinite(p_end)):
                raise ValueError("terminal parameters must be finite")
        else:
            p_end = None
        limit = max_iterations or opts.max_iterations
        self.qp.resume(condense=limit == 1)
        line_search = opts.line_search and not (limit == 1 and opts.real_time_full_step)
        return _Solve(
            x0=x0, s=s, q=q, params=params, p_end=p_end, h=h, limit=limit,
            line_search=line_search,
            # Multipliers serve what follows a step: the line search, the KKT check, the
            # exact Hessian; a real-time iteration needs none of them.
            read_duals=line_search or limit > 1 or opts.hessian is Hessian.EXACT,
            rho_e=opts.elastic_penalty,
            lam_dyn=np.zeros((N, nx)),  # the first iteration is Gauss–Newton
            lam_nodes=[np.zeros((len(nodes), c.size)) for c, nodes, _ in
                       self.qp.node_constraints])

    def _iterate(self, st: _Solve) -> bool:
        """One SQP iteration; True when the solve ends."""
        opts = self.options
        if st.point is None:
            st.point = self._linearize(st, st.s, st.q)
        st.objective, soft, hard, st.viol = st.point
        st.at_trial = None
        if st.full_step:
            # The KKT conditions at the new point with the last QP's multipliers: when
            # they hold, the QP here (whose step would vanish) need not be solved.
            stat, comp = self.qp.kkt_with(st.duals)
            if max(stat, comp) <= opts.tolerance and st.viol <= opts.constraint_tolerance:
                st.stat, st.comp, st.status = stat, comp, SQPStatus.CONVERGED
                st.iterations -= 1  # no QP solved in this iteration
                return True
        d, elastic = self._solve_qp(st)
        if d is None:
            return True
        qp, N = self.qp, self.N
        dss = d[: qp.n_s].reshape(N + 1, self.nx)
        # The initial-state rows' solution, exactly (Clarabel meets them to its
        # tolerance): a full step ends at the measured x0, which the merit weighs.
        dss[0] = (st.x0 - st.s[0]) / self.Dx
        dqs = d[qp.n_s: qp.n_s + qp.n_q].reshape(N, self.nu)
        z = np.concatenate([dss[:-1], dqs], axis=1)
        st.stat = self._qp_stationarity(z, dss[-1])
        st.step = float(np.abs(d[: qp.n_s + qp.n_q]).max(initial=0.0))
        if st.stat <= opts.tolerance and st.step <= opts.step_tolerance:
            return self._at_stationary_point(st, dss, dqs)
        if elastic > opts.constraint_tolerance:
            st.rho_e = min(10.0 * st.rho_e, opts.elastic_penalty_max)
        ds, dq = dss * self.Dx, dqs * self.Du
        alpha, trial = 1.0, None
        st.point = None
        if st.line_search:
            alpha, trial = self._line_search(st, d, z, dss, ds, dq, soft, hard, elastic)
        st.history.append({"objective": st.objective, "stationarity": st.stat,
                           "violation": st.viol, "step": st.step, "alpha": alpha,
                           "mu": st.mu, "rho_e": st.rho_e})
        st.s, st.q = st.s + alpha * ds, st.q + alpha * dq
        # (a KKT check at the new point certifies it: after a small step, or a step along a
        # valley the QP barely curves, whose length its tolerance decides)
        st.full_step = alpha == 1.0 and (st.step <= opts.step_tolerance
                                         or st.stat <= opts.tolerance)
        if st.line_search:
            st.at_trial = trial
            if alpha <= opts.min_step_length or (alpha < 1.0
                                                 and alpha * st.step <= STALLED_MOVE):
                return self._after_short_step(st)
        return False

    def _solve_qp(self, st: _Solve):
        """(d, elastic slack sum) of the QP as set up, or (None, 0) with the failure."""
        def infeasible(result):
            return result.get_solution_result() in (SolutionResult.kInfeasibleConstraints,
                                                    SolutionResult.kInfeasibleOrUnbounded)

        result = self._run_qp(st)
        extra = self.options.retry_regularization
        if not (result.is_success() or infeasible(result)) and extra > st.boost:
            (Hs, HNs), (gs, gNs) = self.qp.hessian, self.qp.gradient
            add, st.boost = extra - st.boost, extra
            self.qp.set_costs(Hs + add * np.eye(Hs.shape[-1]), gs,
                              HNs + add * np.eye(HNs.shape[-1]), gNs)
            result = self._run_qp(st)
        if not result.is_success():
            code = result.get_solution_result()
            # The terminal sets are elastic: an infeasible QP has inconsistent hard
            # constraints (e.g. a state bound out of reach of the input bounds).
            st.status = SQPStatus.QP_INFEASIBLE if infeasible(result) else SQPStatus.QP_FAILED
            st.message = f"{st.status.value} ({code.name})"
            return None, 0.0
        st.duals = self.qp.duals(result) if st.read_duals else None
        if self.options.hessian is Hessian.EXACT:  # the next iteration's constraint curvature
            st.lam_dyn = st.duals[0].reshape(self.N, self.nx)
            st.lam_nodes = [self.qp.duals_of(st.duals, b).reshape(len(nodes), c.size)
                            for c, nodes, b in self.qp.node_constraints]
        return self.qp.step(result)

    def _run_qp(self, st: _Solve):
        t0 = time.perf_counter()
        result = self.qp.solve(self._solver, self._solver_options)
        st.qp_time += time.perf_counter() - t0
        st.qp_iterations += self.qp.last_iterations
        st.result = result
        return result

    def _qp_stationarity(self, z, dxN) -> float:
        """||H d||_inf / max(1, ||g||_inf): the Lagrangian gradient at the linearisation
        point with the QP's multipliers (= -H d at the QP's solution)."""
        Hs, HNs = self.qp.hessian
        gs, gNs = self.qp.gradient
        Hd = max(np.abs(np.einsum("kij,kj->ki", Hs, z)).max(initial=0.0),
                 np.abs(HNs @ dxN).max(initial=0.0))
        gnorm = max(np.abs(gs).max(initial=0.0), np.abs(gNs).max(initial=0.0), 1.0)
        return float(Hd) / gnorm

    def _at_stationary_point(self, st: _Solve, dss, dqs) -> bool:
        """A stationary linearisation point: converged where feasible; else the elastic
        weight is raised (with a full step) until it reaches its limit (infeasible)."""
        opts = self.options
        if st.viol <= opts.constraint_tolerance:
            st.status = SQPStatus.CONVERGED
            return True
        if st.rho_e >= opts.elastic_penalty_max:
            st.status = SQPStatus.INFEASIBLE  # a stationary point of the violation
            return True
        st.rho_e = min(10.0 * st.rho_e, opts.elastic_penalty_max)
        st.s, st.q = st.s + dss * self.Dx, st.q + dqs * self.Du
        st.point, st.full_step = None, False
        return False

    def _line_search(self, st: _Solve, d, z, dss, ds, dq, soft, hard, elastic):
        """Backtracking on the exact-penalty merit with a filter; (alpha, (J, violation)
        at the accepted point)."""
        opts, qp = self.options, self.qp
        st.mu = max(st.mu, 1.5 * qp.dual_bound(st.duals) + 1e-8)
        phi0 = st.objective + st.mu * hard
        gs, gNs = qp.gradient
        sig = d[qp.n_s + qp.n_q:]
        grad_dir = float(np.sum(gs * z) + gNs @ dss[-1])
        dphi = min(grad_dir + self.ocp.soft_penalty * (float(np.sum(sig)) - soft)
                   + st.mu * (elastic - hard), 0.0)
        noise = 1e-13 * max(1.0, abs(phi0))  # merit changes below rounding
        # A short step between points that hold the hard constraints to tolerance, the
        # objective no worse within rounding: the merit's change is then mu times the
        # QP's feasibility noise (at the path's end, J ~ 1e-12, arm_cartesian), which no
        # step decreases. Taken whole, once in a row; the KKT check at the new point
        # decides.
        unresolved = (not st.unresolved and st.step <= opts.step_tolerance
                      and st.viol <= opts.constraint_tolerance)
        st.unresolved = False
        alpha, trial_point = 1.0, None
        while True:
            # The full step, after a full step: the next QP set up there, kept if taken
            # (where steps were cut, a trial costs only the merit function).
            if alpha == 1.0 and st.last_alpha == 1.0:
                try:
                    trial_point = self._linearize(st, st.s + ds, st.q + dq)
                except NonFiniteQPDataError:  # the model is not defined there: step shorter
                    trial_point, J_t, h_t, vmax_t, trial = None, np.inf, np.inf, np.inf, np.inf
                else:
                    J_t, _, h_t, vmax_t = trial_point
                    trial = J_t + st.mu * h_t
            else:
                trial, J_t, h_t, vmax_t = self._merit(st, st.s + alpha * ds, st.q + alpha * dq,
                                                      st.mu)
            if trial <= phi0 + opts.armijo * alpha * dphi + noise or (
                    alpha <= opts.min_step_length):
                break
            if (unresolved and alpha == 1.0 and vmax_t <= opts.constraint_tolerance
                    and J_t <= st.objective + noise):
                st.unresolved = True
                break
            # Filter acceptance (Wächter & Biegler 2006): progress in the objective or in
            # the violation against every stored pair, which avoids the short steps of
            # the Maratos effect near a solution.
            if all(h_t <= (1 - 1e-5) * hf or J_t <= Jf - 1e-5 * hf
                   for hf, Jf in st.filter + [(hard, st.objective)]):
                if J_t > st.objective - 1e-5 * hard:
                    st.filter.append((hard, st.objective))
                break
            alpha *= opts.backtrack
        if alpha == 1.0 and trial_point is not None:
            st.point = trial_point
        st.last_alpha = alpha
        return alpha, (J_t, vmax_t)

    def _after_short_step(self, st: _Solve) -> bool:
        """No decrease of the merit within rounding: a KKT point if the residuals say so,
        else a retry with the terminal sets weighted higher, else a failure."""
        opts = self.options
        if st.viol <= opts.constraint_tolerance and st.stat <= opts.tolerance:
            st.status = SQPStatus.CONVERGED
        elif st.viol > opts.constraint_tolerance and st.rho_e < opts.elastic_penalty_max:
            st.rho_e = min(10.0 * st.rho_e, opts.elastic_penalty_max)
            return False
        elif st.stat <= opts.tolerance:
            st.status = SQPStatus.INFEASIBLE  # stationary for the elastic problem
        elif self.qp.suspend_screening():
            # The same QP with every row: its inexact solution (to Clarabel's tolerance)
            # differs from the screened one's, which near a solution can decide whether
            # the merit decreases (arm_cartesian, t = 5.71 s).
            return False
        elif opts.retry_regularization > st.boost:  # a better-conditioned step first
            st.boost = opts.retry_regularization
            return False
        else:
            st.status = SQPStatus.LINE_SEARCH_FAILED
        return True

    def _finish(self, st: _Solve, elapsed: float) -> OCPSolution:
        opts = self.options
        objective, viol = st.objective, st.viol
        stopped = st.status is SQPStatus.TIME_LIMIT or (
            st.status is SQPStatus.MAX_ITERATIONS and st.iterations == st.limit)
        if st.result is not None and stopped:
            # Objective and violation at the returned point: the line search's last trial,
            # else evaluated here; a full-step real-time iteration keeps those of its
            # linearisation point (as its stationarity).
            if st.at_trial is not None:
                objective, viol = st.at_trial
            elif st.line_search or st.limit > 1:
                _, objective, _, viol = self._merit(st, st.s, st.q, 0.0)
        multipliers = {}
        if st.duals is not None and st.result is not None and st.result.is_success():
            multipliers["dynamics"] = st.duals[0].reshape(self.N, self.nx)
        q = self.ocp.input_bounds.clip(st.q)  # the QP's steps keep the box up to 1e-15
        soft, miss, where = self._soft_miss(st.s)
        message = st.message or st.status.value
        if soft > opts.constraint_tolerance:
            message = f"{message}; soft bound missed: {where}"
        return OCPSolution(
            x=st.s, u=q, status=st.status, iterations=st.iterations,
            objective=float(objective), kkt_residual=float(max(st.stat, st.comp, viol)),
            stationarity=float(st.stat), constraint_violation=float(viol),
            soft_violation=soft, step_norm=float(st.step),
            solve_time=elapsed, qp_time=st.qp_time, qp_iterations=st.qp_iterations,
            message=message, multipliers=multipliers,
            history=st.history, tolerance=opts.constraint_tolerance, soft_miss=miss)

    # ------------------------------------------------------------------ evaluation
    def _stage(self, st: _Solve, x, u, derivatives: bool, x_end=None):
        """(cost, gradient (N, m), Hessian (N, m, m)) of the nodes (x, u); with
        ``x_end`` the residual's terminal row evaluated in the same call where the
        description asks for it (`ResidualCost.terminal_input`)."""
        c, h = self.ocp.stage_cost, st.h
        if not derivatives:
            r = c.value(x, u, st.params)
            return float(np.sum(h[:, None] * r * (r @ c.weights.T))), None, None
        if x_end is not None and c.terminal_input is not None and st.params is None:
            r, rx, ru = c.residual(np.vstack([x, x_end]), np.vstack([u, c.terminal_input()]),
                                   None)
            c.terminal_row(x_end, r[-1], rx[-1])
            r, rx, ru = r[:-1], rx[:-1], ru[:-1]
        else:
            r, rx, ru = c.residual(x, u, st.params)
        Wr = r @ c.weights.T
        value = float(np.sum(h[:, None] * r * Wr))
        h3 = h[:, None, None]
        J = np.concatenate([rx, ru], axis=2)
        g = 2.0 * h3[:, 0] * np.einsum("kri,kr->ki", J, Wr)
        H = 2.0 * h3 * (np.swapaxes(J, 1, 2) @ (c.weights @ J))
        if c.curvature is not None:
            Hxx, Hxu, Huu = c.curvature(x, u, st.params, Wr)
            C = np.concatenate([np.concatenate([Hxx, Hxu], 2),
                                np.concatenate([np.swapaxes(Hxu, 1, 2), Huu], 2)], 1)
            H = self._project_nodes(H + 2.0 * h3 * C)
        return value, g, H

    def _terminal_value(self, st: _Solve, xN):
        tc = self.ocp.terminal_cost
        if tc is None:
            return 0.0, np.zeros(self.nx), np.zeros((self.nx, self.nx))
        v, g, H = tc.fun(xN) if st.p_end is None else tc.fun(xN, st.p_end)
        return float(v), np.asarray(g, float), _project_psd(np.asarray(H, float)[None])[0]

    def _box_violation(self, s, b):
        o = self.ocp
        lo, up, xs = o.state_bounds.lower[b], o.state_bounds.upper[b], s[1:, b]
        return (np.maximum(lo - xs, 0) + np.maximum(xs - up, 0)) / self.Dx[b]

    def _soft_miss(self, s) -> tuple[float, float, str]:
        """(largest scaled soft violation, the same in the state's units, where: the
        state, its node and the bound), at nodes 1..N."""
        b = self.qp.soft_states
        scaled = self._box_violation(s, b)
        if not scaled.size or scaled.max() <= 0:
            return 0.0, 0.0, ""
        k, j = np.unravel_index(int(np.argmax(scaled)), scaled.shape)
        i = int(b[j])
        miss = float(scaled[k, j] * self.Dx[i])
        names = getattr(self.ocp.dynamics, "state_names", ())
        name = names[i] if len(names) == self.nx else f"x[{i}]"
        lo, up = self.ocp.state_bounds.lower[i], self.ocp.state_bounds.upper[i]
        side = f">= {lo:.6g}" if s[k + 1, i] < lo else f"<= {up:.6g}"
        return float(scaled[k, j]), miss, f"{name} {side} by {miss:.3g} at node {k + 1}"

    def _violations(self, st: _Solve, s, q, Phi, terminal=None):
        """(soft violation in scaled units, hard violation, max hard violation), the hard
        one over every hard row of the QP, the initial state's included; ``terminal``:
        the terminal sets' violations at s[-1] where already known."""
        o = self.ocp
        dyn = np.abs((Phi - s[1:]) / self.Dx)
        hard = [self.initial_state_miss(st, s[0]), dyn.reshape(-1)]
        ib = o.input_bounds
        hard.append((np.maximum(ib.lower - q, 0) + np.maximum(q - ib.upper, 0)).reshape(-1)
                    / self._Du_rows)
        soft = float(np.sum(self._box_violation(s, self.qp.soft_states)))
        hard.append(self._box_violation(s, self.qp.hard_states).reshape(-1))
        for c, nodes, _ in self.qp.node_constraints:
            val = c.fun(s[nodes], q[nodes])[0]
            hard.append((np.maximum(c.lower - val, 0) + np.maximum(val - c.upper, 0)).reshape(-1))
        if terminal is None:
            terminal = [np.abs(ts.evaluate(s[-1], st.p_end)[0])
                        if isinstance(ts, TerminalEquality)
                        else np.atleast_1d(ts.violation(s[-1], st.p_end))
                        for ts, *_ in self.qp.terminal_rows]
        hard = np.concatenate(hard + list(terminal))
        return soft, float(np.sum(hard)), float(np.max(hard, initial=0.0))

    def initial_state_miss(self, st: _Solve, s0) -> np.ndarray:
        """|s_0 - x_0| / D_x: the initial-state rows' violation at a point whose first node
        is s0 (0 unless the point was set up before the measurement, `drake_mpfc.ocp.rti`)."""
        return np.abs(s0 - st.x0) / self.Dx

    def _merit(self, st: _Solve, s, q, mu):
        """(phi = J + rho soft + mu hard, J + rho soft, hard violation, its largest entry)."""
        Phi = rk4(self.ocp.dynamics, s[:-1], q, st.h, self.ocp.substeps)
        J = self._stage(st, s[:-1], q, False)[0] + self._terminal_value(st, s[-1])[0]
        soft, hard, hard_max = self._violations(st, s, q, Phi)
        J += self.ocp.soft_penalty * soft
        return J + mu * hard, J, hard, hard_max

    # ------------------------------------------------------------------ QP update
    def _linearize(self, st: _Solve, s, q):
        """Set the QP up at (s, q); the OCP there: (J + rho soft violation, soft violation,
        hard violation, its largest entry), the line search's merit function in parts.

        `NonFiniteQPDataError` where the model or the cost is not finite there (checked before
        anything reaches the QP)."""
        o, nx = self.ocp, self.nx
        Dx = self.Dx
        with np.errstate(all="ignore"):  # a non-finite value is reported, not warned of
            Phi, A, B = rk4_with_sensitivities(o.dynamics, s[:-1], q, st.h, o.substeps)
            check_finite("linearisation of the dynamics", Phi, A, B)
            try:
                J, g, H = self._stage(st, s[:-1], q, True, s[-1])
                JN, gN, HN = self._terminal_value(st, s[-1])
                check_finite("cost", J, g, H, JN, gN, HN)
                if self.options.hessian is Hessian.EXACT and np.any(st.lam_dyn):
                    H = _project_psd(H + self._lagrangian_curvature(st, s[:-1], q, self._D))
            except np.linalg.LinAlgError as err:  # eigh of a non-finite Hessian
                raise NonFiniteQPDataError(f"non-finite cost curvature ({err})") from None
        reg = self.options.regularization + st.boost
        # (constraints first: a condensed QP's costs need the new linearisation's map)
        terminal = self.qp.set_constraints(st.x0, s, q, Phi, A, B, st.rho_e, st.p_end)
        self.qp.set_costs(H * self._DD + reg * np.eye(nx + self.nu), g * self._D,
                          HN * self._DD[:nx, :nx] + reg * np.eye(nx), gN * Dx)
        soft, hard, viol = self._violations(st, s, q, Phi, terminal)
        return J + JN + o.soft_penalty * soft, soft, hard, viol

    def set_up_at(self, x0, x, u, params=None, steps=None, terminal_params=None):
        """Set the QP up at the point (x, u) (for tests that check a solution's KKT
        conditions from the program itself, `QPSubproblem.stationarity_from_duals`)."""
        st = self._start(x0, x, u, params, 1, steps, terminal_params)
        return self._linearize(st, st.s, st.q)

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

    def _lagrangian_curvature(self, st: _Solve, x, u, D):
        """Curvature of the shooting rows (Phi - x_{k+1}) / D_x and of the node
        constraints, weighted by the last QP's multipliers (Newton-type SQP)."""
        o = self.ocp
        h = np.tile(st.h, 2 * (self.nx + self.nu))  # the perturbed copies' intervals

        def shooting(xp, up):
            _, A, B = rk4_with_sensitivities(o.dynamics, xp, up, h, o.substeps)
            return A, B

        H = self._constraint_curvature(shooting, x, u, st.lam_dyn / self.Dx, D)
        for (c, nodes, _), nu in zip(self.qp.node_constraints, st.lam_nodes):
            if np.any(nu):
                H[nodes] += self._constraint_curvature(
                    lambda xp, up: c.fun(xp, up)[1:], x[nodes], u[nodes], nu, D)
        return H


def _project_psd(H, floor: float = 0.0):
    """Symmetrise a stack of matrices and clip their eigenvalues at ``floor``."""
    return _clip_eigenvalues(H, floor, False)[0]


def _clip_eigenvalues(H, floor: float, every: bool):
    """(the stack H symmetrised, the eigenvalues of each block clipped at ``floor``,
    whether every block needed it). The eigenvalues alone first (half the time of eigh),
    and eigh on the blocks that need it, the others kept as they are; ``every``: eigh on
    all at once (the same result where every block needs it)."""
    H = 0.5 * (H + np.swapaxes(H, -1, -2))
    if every:
        lam, V = np.linalg.eigh(H)
        low = lam[..., 0] < floor
        if not low.all():
            lam, V = lam[low], V[low]
    else:
        low = np.linalg.eigvalsh(H).min(axis=-1) < floor
        if not low.any():
            return H, False
        lam, V = np.linalg.eigh(H[low])
    clipped = (V * np.maximum(lam, floor)[..., None, :]) @ np.swapaxes(V, -1, -2)
    if low.all():
        return clipped, True
    H[low] = clipped
    return H, False


class _NodeProjection:
    """`_project_psd` of the stage's node blocks, eigh on all of them at once while the
    last stack had every block clipped (the robot's MPFC along the path: all 30, where
    the eigenvalues first would cost 0.1 ms a linearisation for nothing)."""

    def __init__(self):
        self.every = False

    def __call__(self, H, floor: float = 0.0):
        H, self.every = _clip_eigenvalues(H, floor, self.every)
        return H
