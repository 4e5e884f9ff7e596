"""Sampled-data MPFC (5.6)/(5.19): an `MPFCProblem` solved every δ, as a Drake system."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from drake_mpfc.bounds import check_flag
from drake_mpfc.ocp.rti import RTI_QP_TOLERANCE, RealTimeIteration
from drake_mpfc.ocp.shooting import rk4_over, simulate
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver, SQPStatus
from drake_mpfc.plants.disturbance import InputDisturbanceModel
from drake_mpfc.problems.mpfc import MPFCProblem, mpfc_ocp
from drake_mpfc.problems.terminal import ZeroTerminalConstraint
from drake_mpfc.timing import IntegratorChainTimingLaw

from .base import Decision, SampledDataController, usable
from .status import SolverStatus

MULTISTART_ITERATIONS = 25
"""SQP iterations of each guess of a multistart before the best goes on (the car far
from the path, N = 40: its good guesses converge in 12-25, a bad one runs to 200)."""


def box_corners(w, lower, upper) -> list:
    """The inputs of a multistart's guesses: w with its entries that have a finite box at
    the corners of that box pulled 10 % inside (2^n of them); with more than 3 such
    entries, each at either side with the others at w (2 n, not 2^n)."""
    w, lower, upper = (np.asarray(a, dtype=float) for a in (w, lower, upper))
    boxed = np.flatnonzero(np.isfinite(upper - lower))
    if not boxed.size:
        return []
    lo, up = lower[boxed], upper[boxed]
    sides = np.stack([lo + 0.1 * (up - lo), up - 0.1 * (up - lo)])  # (2, n)
    if boxed.size <= 3:
        choices = [enumerate(c) for c in itertools.product((0, 1), repeat=boxed.size)]
    else:
        choices = [[(j, side)] for j in range(boxed.size) for side in (0, 1)]
    corners = []
    for choice in choices:
        c = w.copy()
        for j, side in choice:
            c[boxed[j]] = sides[side, j]
        corners.append(c)
    return corners


def preference(sol) -> tuple:
    """Which of several solves of one sample to apply (the least key): an applicable
    plan (`usable`, or the least-violation plan of an infeasible OCP) before a failure,
    a feasible one before an infeasible one, then the least objective (the least
    violation among infeasible ones)."""
    if not (usable(sol) or sol.status is SQPStatus.INFEASIBLE):
        return (2, 0.0)
    if sol.constraint_violation > sol.tolerance:
        return (1, sol.constraint_violation)
    return (0, sol.objective)


class MPFC(SampledDataController):
    """Sampled-data MPFC (5.6)/(5.19) of an `MPFCProblem`.

    @system
    name: MPFC
    input_ports:
    - estimated_state
    - path_state
    - estimated_disturbance (only for an `InputDisturbanceModel` plant)
    output_ports:
    - control
    - virtual_input
    - path_parameter
    - reference
    - predicted_trajectory
    - solver_status
    @endsystem

    ``path_state`` is the timing law's z from the diagram (the predicted value of
    (5.6f)). Angles listed in ``periodic_states`` are moved, at the first sample, to
    the 2π-branch nearest the path; the same shift is applied to every later
    measurement (a measured configuration is otherwise taken as it is).

    Offset-free MPFC: where the problem's plant is an `InputDisturbanceModel`
    (x' = f(x, u + d), or f(x, u ∘ (1 + d))), the controller has the input
    ``estimated_disturbance`` d̂ (from a `DisturbanceEstimator`) and each sample's OCP
    predicts with d = d̂ (`set_disturbance`; the object face `solve` uses the disturbance
    last set). A real-time iteration's
    preparation is made with the d̂ of its sample, its feedback applied with that of the
    next: d̂ moves little between samples.

    ``options.max_iterations = 1`` gives a real-time iteration; the first sample then
    still runs ``first_iterations`` SQP iterations. ``options.time_limit`` (an SQP that
    must answer within its sample, `SQPOptions.time_limit`) bounds every later sample's
    solve, from the measurement; the first sample's is not limited.

    ``multistart`` (off by default): the first sample's SQP starts from `_cold_start`'s
    guess and from the rollouts under the corners of the plant's input box
    (`_cold_starts`), and the plan applied is the best of those solves (`preference`).
    The OCP is not convex: a car at rest facing away from the path is a local minimum
    (u1 >= 0 holds with a positive multiplier, and at u1 = 0 steering moves nothing), and
    the cold start's SQP ends there; a corner (full speed, full lock) starts the SQP at
    the turn. Later samples start from the shifted plan as always.

    ``fixed_grid`` (default: when the OCP's interval h is a multiple k > 1 of δ):
    the OCP's nodes stay at the instants t_0 + j h while the samples move by δ, so the
    first interval is shortened to the next such instant and the horizon shrinks by up
    to h - δ. The previous prediction then remains a feasible plan on the new grid
    (its inputs are constant between the same instants). Shifting a uniform grid by δ
    instead asks each piece of v to do what two pieces did: at the end of the path a
    plan that stops exactly at θ = 0 has no successor with θ' >= 0, θ <= 0.

    Each sample's solve is split into two phases (`drake_mpfc.ocp.rti`; ``prepare``,
    default on): at the end of a sample's update the QP of the next sample is prepared
    at the shifted prediction, its first node the state predicted from the measurement
    under the applied input; the next sample only puts its measurement into the
    initial-state constraint and solves that QP, and an SQP iterates on from there
    (``status.solve_time``: the feedback time, ``status.preparation_time``: the
    preparation's). ``rti_qp_tolerance`` is the
    Clarabel tolerance of those QPs (`RTI_QP_TOLERANCE`; None: ``options.qp_tolerance``),
    their other Clarabel settings `drake_mpfc.ocp.rti.RTI_QP_OPTIONS`; the converged first
    sample keeps ``options.qp_tolerance``.

    At the path's end. Once the measured θ is at θ1 (up to 1e-6 of the path's length)
    a sample's OCP has no zero terminal constraint and a hard θ <= θ1, started from
    θ = θ1: `mpfc_ocp` with ``at_end``, solved by a second solver (``end_solver``, built
    at the first such sample). θ stays at θ1 from there, so the path-following task is
    done and what is left is the set point (p(θ1), ũ) with the same stage cost; the end
    penalty is a constant. The terminal equality x(T_p) = p(θ1) (or y(T_p) = p(θ1), e'(T_p) = 0)
    is then a point-to-point constraint from the measured state, and a measurement
    off p(θ1) by noise (or a plant pushed off it by an input bias) is in general not in
    its reach: the car cannot drive backwards (u1 >= 0) nor, at rest, sideways, so
    the QP linearised at rest is infeasible and every such sample was a relaxed
    (elastic) solve or a line-search failure, reported as a fallback. No feedback can
    hold the state at p(θ1) under such faults; the set-point OCP with E = R^n is
    feasible from every state (hard input box, soft state bounds), so each sample is
    solved, and the path error stays at what the inputs can correct. Relaxing the
    terminal set soundly inside the OCP instead (an elastic solve accepted when its
    violation is within the noise) would need the noise level, which the controller
    does not know; imposing it while θ(T_p) < θ1 only would drop it along the last
    horizon of the path, where it still serves convergence to the path (Corollary 5.1).
    This is done for a first-order timing law θ' = l(θ, v) (the state-space MPFC
    (5.6), the car), where θ <= θ1 hard is feasible from θ = θ1 (v at its lower bound).
    With an integrator chain the OCP stays as it is: θ at θ1 does not stop θ', the end
    OCP would need θ' = 0 there, and the zero-path-error terminal set (e, e') = 0 of
    output MPFC (relative degree >= 2, a fully actuated arm) is in reach from states
    near it. An `EllipsoidTerminalRegion` (5.25) is kept too: it has an interior and
    the terminal law renders it invariant.
    """

    def __init__(self, problem: MPFCProblem, period: float, options: SQPOptions | None = None,
                 first_iterations: int = 200, fixed_grid: bool | None = None,
                 rti_qp_tolerance: float | None = RTI_QP_TOLERANCE, prepare: bool = True,
                 multistart: bool = False):
        pl = problem.plant
        super().__init__(period, pl.nx, pl.nu, nz=problem.nz, nv=1)
        if period > problem.horizon:
            raise ValueError(f"period δ = {period} exceeds the horizon T_p = {problem.horizon}")
        self.problem = problem
        self.ocp, self.residual = mpfc_ocp(problem)
        self.solver = SQPSolver(self.ocp, options)
        self._end_solver = None
        self.prediction_grid = (self.ocp.intervals, self.ocp.step)
        self.set_input_interval(self.ocp.step)
        self.first_iterations = int(first_iterations)
        self.multistart = check_flag(multistart, "multistart")
        ratio = self.ocp.step / period
        multiple = ratio > 1 + 1e-9 and abs(ratio - round(ratio)) < 1e-9 * ratio
        if fixed_grid and not multiple:
            raise ValueError(f"fixed_grid needs an OCP interval h = {self.ocp.step:g} that is "
                             f"a multiple (> 1) of the period δ = {period:g}")
        self.fixed_grid = multiple if fixed_grid is None else bool(fixed_grid)
        self._rti = self._prepared = None
        if prepare:
            one = self.solver.options.max_iterations == 1
            self._rti = RealTimeIteration(self.solver,
                                          qp_tolerance=rti_qp_tolerance if one else None)
        self._disturbance = None
        if isinstance(pl, InputDisturbanceModel):
            self._disturbance = self.DeclareVectorInputPort("estimated_disturbance", pl.nu)
        self._theta = self.DeclareVectorOutputPort(
            "path_parameter", 1, lambda c, o: o.SetFromVector(self._z_now(c)[:1]),
            {self.all_state_ticket()})
        self._reference = self.DeclareVectorOutputPort(
            "reference", pl.ny,
            lambda c, o: o.SetFromVector(problem.path(self._clip(self._z_now(c)[0]))),
            {self.all_state_ticket()})

    def get_estimated_disturbance_input_port(self):
        """The input d̂ of offset-free MPFC (None where the plant has no disturbance)."""
        return self._disturbance

    def set_disturbance(self, d) -> None:
        """The constant input disturbance d the OCP predicts with (`InputDisturbanceModel`)."""
        if self._disturbance is None:
            raise TypeError("set_disturbance needs a problem whose plant is an "
                            "InputDisturbanceModel")
        self.problem.plant.disturbance = d

    def _on_sample(self, context, state):
        if self._disturbance is not None:
            d = self._disturbance.Eval(context)
            if np.all(np.isfinite(d)):
                self.set_disturbance(d)
        super()._on_sample(context, state)

    def get_path_parameter_output_port(self):
        return self._theta

    def get_reference_output_port(self):
        return self._reference

    def _clip(self, theta):
        return float(np.clip(theta, *self.problem.path.domain))

    def _z_now(self, context):
        d = self.decision(context)
        return d.x_pred[0, self.nx:] if d is not None else np.r_[self.problem.path.domain[0],
                                                                np.zeros(self.nz - 1)]

    # ------------------------------------------------------------------ the solve
    def branch_offset(self, x, z) -> np.ndarray:
        """2π multiples moving the periodic states to the branch nearest p(θ)."""
        pb = self.problem
        offset = np.zeros(pb.nx)
        if pb.periodic_states and pb.output_constant_jacobian is not None:
            # (a nonlinear output is 2π-periodic in these states: any branch serves)
            y_ref = pb.path(self._clip(z[0]))
            target = np.linalg.lstsq(pb.output_constant_jacobian, y_ref, rcond=None)[0]
            for i in pb.periodic_states:
                offset[i] = 2 * np.pi * np.round((target[i] - x[i]) / (2 * np.pi))
        return offset

    def at_end(self, z) -> bool:
        """θ = z[0] is at the path's end θ1 (up to 1e-6 of the path's length)."""
        lo, hi = self.problem.path.domain
        return bool(z[0] >= hi - 1e-6 * (hi - lo))

    @property
    def end_ocp_differs(self) -> bool:
        """The OCP at the path's end is its own: a zero terminal constraint with a
        first-order timing law (see the class notes)."""
        return (isinstance(self.problem.terminal, ZeroTerminalConstraint)
                and self.problem.nz == 1)

    @property
    def end_solver(self) -> SQPSolver:
        """The solver of the OCP at the path's end (`mpfc_ocp` with ``at_end``): the
        main solver where that OCP is not its own (`end_ocp_differs`)."""
        if self._end_solver is None:
            if self.end_ocp_differs:
                ocp, _ = mpfc_ocp(self.problem, at_end=True)
                self._end_solver = SQPSolver(ocp, self.solver.options)
            else:
                self._end_solver = self.solver
        return self._end_solver

    def _check_measurement(self, x, z):
        """θ must lie in the path's domain, up to 1e-6 of its length (the OCP extends the
        path beyond it only for iterates, not for measurements)."""
        lo, hi = self.problem.path.domain
        tol = 1e-6 * (hi - lo)
        if not lo - tol <= z[0] <= hi + tol:
            raise ValueError(f"path_state θ = {z[0]:.6g} lies outside the path's domain "
                             f"[{lo:.6g}, {hi:.6g}]")

    def _initial_memory(self, x, z):
        return {"offset": self.branch_offset(x, z)}

    def grid(self, t: float, origin: float):
        """(interval lengths (N,), node times relative to t (N+1,)) of the OCP at t;
        with ``fixed_grid`` the nodes are the instants origin + j h after t."""
        N, h = self.ocp.intervals, self.ocp.step
        first = h - (t - origin) % h if self.fixed_grid else h
        if first < 1e-6 * h:  # on an instant, up to rounding
            first = h
        # (to 1e-9 h: the grids of a cycle repeat to the bit, so do their cached RK4 maps)
        first = h * round(first / h, 9)
        steps = np.full(N, h)
        steps[0] = first
        nodes = np.zeros(N + 1)
        np.cumsum(steps, out=nodes[1:])
        return steps, nodes

    def _solve(self, t, x, z, previous):
        memory = previous.memory if previous is not None else self._initial_memory(x, z)
        memory = {**memory, "grid_origin": memory.get("grid_origin", t)}
        xa0 = np.r_[x + memory["offset"], z]
        nu = self.nu
        steps, offsets = self.grid(t, memory["grid_origin"])
        at_end = self.end_ocp_differs and self.at_end(z)
        prepared, preparation = None, 0.0
        if at_end:
            self._prepared = None  # the end's OCP is another program
        else:
            prepared = self._take_preparation(t, previous)
        if prepared is not None:
            sol = self._rti.feedback(prepared, xa0)
            preparation = prepared.preparation_time
        else:
            if previous is not None:
                xg, ug = self._warm_start(previous, t, offsets)
                xg[0] = xa0
                iterations = time_limit = None
                guesses = [(xg, ug)]
            else:
                guesses = self._cold_starts(xa0, steps)
                iterations = max(self.first_iterations, self.solver.options.max_iterations)
                time_limit = np.inf  # the converged first sample
            if previous is not None and self._rti is not None and not at_end:
                # both phases now: the measurement waits for both
                prepared = self._rti.prepare(xg, ug, steps=steps)
                sol = self._rti.feedback(prepared, xa0)
                preparation = prepared.preparation_time
                sol.solve_time += preparation
            else:
                if at_end:
                    xa0[self.nx] = min(xa0[self.nx], self.problem.path.domain[1])
                sol = self._best_of(self.end_solver if at_end else self.solver, xa0, guesses,
                                    steps, iterations, time_limit)
        # Locally infeasible (e.g. far from the path, the terminal set out of reach in
        # T_p): apply the least-violation (elastic) solution, flagged as a fallback.
        relaxed = sol.status is SQPStatus.INFEASIBLE
        status = SolverStatus.of(sol, fallback=relaxed, message=(
            "infeasible; terminal set relaxed" if relaxed else None),
            preparation_time=preparation)
        beyond = self._beyond_end(sol.x[:, self.nx], offsets)
        if beyond is not None:
            # A relaxed (or merely iterated) plan that takes θ past the path's end: not
            # applied; the base falls back on the previous plan, which kept θ inside.
            status = SolverStatus(False, False, sol.iterations, sol.kkt_residual,
                                  sol.solve_time, f"{sol.message}; θ = {beyond:.6g} beyond "
                                  f"the path's end in the first sample", outcome=sol.status,
                                  preparation_time=preparation)
            return Decision(t=t, u=sol.u[0, :nu].copy(), v=sol.u[0, nu:].copy(), x_pred=sol.x,
                            u_pred=sol.u, step=self.ocp.step, status=status, solution=None,
                            memory=memory, offsets=offsets)
        decision = Decision(t=t, u=sol.u[0, :nu].copy(), v=sol.u[0, nu:].copy(), x_pred=sol.x,
                            u_pred=sol.u, step=self.ocp.step, status=status, solution=sol,
                            memory=memory, offsets=offsets)
        if self._rti is not None and not (relaxed or at_end) and usable(sol):
            try:
                self._prepare_next(decision, xa0)
            except Exception:  # e.g. non-finite QP data: the next sample runs both phases
                self._prepared = None
        return decision

    # ------------------------------------------------------------------ RTI phases
    def _prepare_next(self, decision: Decision, xa0):
        """The preparation phase of the next sample (t + δ): the QP set up at this
        decision's prediction shifted there, its first node the state predicted from
        xa0 under the inputs this decision applies."""
        t_next = decision.t + self.period
        steps, offsets = self.grid(t_next, decision.memory["grid_origin"])
        xg, ug = self._warm_start(decision, t_next, offsets)
        xg[0] = self._predicted_state(decision, xa0, self.period)
        self._prepared = (decision, t_next, self._rti.prepare(xg, ug, steps=steps))

    def _take_preparation(self, t, previous):
        """The prepared iteration for (t, previous), if one was prepared for them."""
        if self._prepared is None or previous is None:
            return None
        source, t_next, prepared = self._prepared
        self._prepared = None
        # (the decision may come back as a copy of itself, e.g. from a Drake context)
        same = source is previous or (
            source.t == previous.t and np.array_equal(source.x_pred, previous.x_pred)
            and np.array_equal(source.u_pred, previous.u_pred))
        return prepared if same and abs(t - t_next) <= 1e-9 * self.period else None

    def _predicted_state(self, decision: Decision, xa0, tau: float):
        """The (augmented) state at decision.t + tau from xa0 under the decision's
        piecewise constant inputs (RK4, the OCP's substeps per interval h)."""
        grid, x, t, k = decision.grid, np.asarray(xa0, dtype=float), 0.0, 0
        N, h = self.ocp.intervals, self.ocp.step
        while t < tau * (1 - 1e-12):
            end = min(grid[k + 1], tau) if k < N else tau
            x = rk4_over(self.ocp.dynamics, x, decision.u_pred[min(k, N - 1)], end - t, h,
                         self.ocp.substeps)
            t, k = end, k + 1
        return x

    def _beyond_end(self, theta, offsets):
        """The largest θ past the path's end (up to 1e-6 of its length) at the nodes of
        the first sample [t, t + δ] (and the first node after it), else None."""
        lo, hi = self.problem.path.domain
        k = int(np.searchsorted(offsets, self.period * (1 - 1e-9))) + 1
        worst = float(np.max(theta[:k + 1]))
        return worst if worst > hi + 1e-6 * (hi - lo) else None

    def _cold_start(self, xa0, steps=None):
        """First guess: the rollout under (ũ, v0) pulled 10% into the input box.

        On a bound the linearisation can be degenerate (the car with u1 = 0 cannot
        steer), which the first SQP iterations would not leave. So can rest: a plant at
        rest whose inputs act on y' only through its speed (a unicycle's turn rate at
        v = 0) with θ at rest is a stationary point of the OCP. With an integrator chain
        the guess therefore moves along the path: v0 = 0.1 θ'_typ / T_p, θ'_typ the
        bound of θ' or, where there is none, one path length per horizon.
        """
        pb, box = self.problem, self.ocp.input_bounds
        v0 = 0.0
        if isinstance(pb.timing, IntegratorChainTimingLaw) and pb.nz > 1:
            lo, hi = pb.path.domain
            top = pb.z_bounds.upper[1]
            typical = top if np.isfinite(top) and top > 0 else (hi - lo) / pb.horizon
            v0 = 0.1 * typical / pb.horizon
        w = np.r_[pb.input_reference, v0]
        width = np.where(np.isfinite(box.upper - box.lower), box.upper - box.lower, 0.0)
        w = np.clip(w, box.lower + 0.1 * width, box.upper - 0.1 * width)
        u = np.tile(w, (self.ocp.intervals, 1))
        return self._rollout(xa0, u, steps), u

    def _rollout(self, xa0, u, steps):
        """The OCP's prediction from xa0 under the inputs u (RK4 on its grid ``steps``,
        None: uniform)."""
        h = self.ocp.step if steps is None else steps
        return simulate(self.ocp.dynamics, xa0, u, h, self.ocp.substeps)

    def _best_of(self, solver, xa0, guesses, steps, iterations, time_limit):
        """The SQP from the one guess; from several (``multistart``): each for at most
        `MULTISTART_ITERATIONS` iterations, and the best (`preference`) on from its end to
        ``iterations`` unless it ended already. Its solve time is that of them all."""
        def solve(xg, ug, limit):
            xg[0] = xa0
            return solver.solve(xa0, xg, ug, max_iterations=limit, steps=steps,
                                time_limit=time_limit)

        if len(guesses) == 1:
            return solve(*guesses[0], iterations)
        solves = [solve(xg, ug, min(iterations, MULTISTART_ITERATIONS)) for xg, ug in guesses]
        best = min(solves, key=preference)
        if best.status is SQPStatus.MAX_ITERATIONS and iterations > best.iterations:
            best = solve(best.x.copy(), best.u.copy(), iterations - best.iterations)
            solves.append(best)
        return dataclasses.replace(best, solve_time=sum(s.solve_time for s in solves))

    def _cold_starts(self, xa0, steps):
        """[(x, u)] of the first sample's solves: `_cold_start`'s; with ``multistart`` also
        the rollouts under `box_corners` of the plant's inputs (v as in `_cold_start`), but
        for one that leaves the model's finite range (a plant driven unstable, say)."""
        first = self._cold_start(xa0, steps)
        if not self.multistart:
            return [first]
        nu, box, w = self.nu, self.ocp.input_bounds, first[1][0]
        guesses = [first]
        for corner in box_corners(w[:nu], box.lower[:nu], box.upper[:nu]):
            u = np.tile(np.r_[corner, w[nu:]], (self.ocp.intervals, 1))
            with np.errstate(all="ignore"):
                x = self._rollout(xa0, u, steps)
            if np.all(np.isfinite(x)):
                guesses.append((x, u))
        return guesses

    def _fallback_input(self, t, x, z):
        """The problem's terminal law, else: hold ũ and stop moving along the path."""
        pb = self.problem
        if pb.terminal_law is not None:
            offset = self.branch_offset(x, z)
            u, v = pb.terminal_law(x + offset, z)
            return np.r_[pb.plant.input_bounds.clip(np.ravel(u)), np.clip(np.ravel(v),
                                                                          *pb.v_bounds)]
        return np.r_[pb.plant.input_bounds.clip(pb.input_reference),
                     np.clip(0.0, *pb.v_bounds)]
