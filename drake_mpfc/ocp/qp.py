"""The QP subproblem of the SQP: one `MathematicalProgram`, built once, updated in place.

Variables: the scaled steps (dx_0..dx_N, du_0..du_{N-1}), one slack per node and soft
state bound, and the elastic slacks of the terminal sets. Costs: one quadratic per node
block (x_k, u_k) and one on x_N, the L1 penalties of the soft bounds and elastic slacks.
Constraints: the multiple-shooting continuity in a fixed sparsity pattern, the measured
initial state, the input box, soft or hard state bounds at nodes 1..N (not at the
measured node 0), node constraints, and the terminal sets (equality, second-order cone,
polytope), each with elastic slacks (Sl1QP) so a QP linearised far from the solution
stays feasible. Each iteration only updates coefficients and bounds of the bindings kept
here (`UpdateCoefficients`, `set_bounds`).

Bound screening: rows of the input and state boxes whose bound lies further from the
linearisation point (d = 0) than a radius are left out of the program handed to Clarabel
(their bounds set to ±inf, which Drake does not pass on), the radius a multiple of the
last step per component. The QP is strictly convex, so the minimiser of this relaxation
is the full QP's minimiser whenever it satisfies the rows left out, with their
multipliers 0; a solution that violates one is solved again with the violated rows
back (`solve`), and a failed relaxation with every row. The answer is the full QP's;
Clarabel's interior-point iterations, whose cost grows with the rows, get cheaper (in
the robot's real-time iteration about 330 of 530 rows are boxes, nearly all inactive).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import (
    BoundingBoxConstraint,
    LinearEqualityConstraint,
    LorentzConeConstraint,
    MathematicalProgram,
)

from .active_set import ActiveSetGuess, HeldGuess
from .condensing import CondensedProgram, fixed_pattern
from .options import check_condensing, check_screening
from .problem import OCP
from .sets import TerminalEllipsoid, TerminalEquality, TerminalPolytope

_SCREEN_MARGIN = 1e-9
"""A solution within this (relative) distance of a row left out counts as touching it."""
_SCREEN_ROUNDS = 2
"""Re-solves with the violated rows back before every row is put back."""


class NonFiniteQPDataError(ValueError):
    """A QP coefficient or bound that is NaN (or an infinite coefficient): the
    linearisation or the cost is not defined at the iterate. Raised before anything is
    handed to Drake, whose checks of such data end the process."""


def check_finite(what: str, *arrays) -> None:
    """Raise `NonFiniteQPDataError` naming ``what`` where an array holds a NaN or an
    infinite entry."""
    for a in arrays:
        a = a.data if sp.issparse(a) else np.asarray(a, dtype=float)
        if not np.isfinite(a).all():  # (the method: no wrapper, on the hot path)
            bad = int(np.count_nonzero(~np.isfinite(a)))
            raise NonFiniteQPDataError(f"non-finite {what} ({bad} of {a.size} entries)")


class QPSubproblem:
    """The QP of one SQP iteration of an `OCP`, in the scaled step variables ``w``."""

    def __init__(self, ocp: OCP, screening: float = 0.0, screening_floor: float = 0.1,
                 condensing: int = 1, active_set: bool = False):
        """``screening``: a box row is left out while its bound is further from d = 0
        than ``screening`` times the last step's largest |d| of its component, and than
        ``screening_floor`` (scaled units); 0 keeps every row. ``condensing``: blocks of
        that many intervals whose inner states Clarabel does not see
        (`drake_mpfc.ocp.condensing`); 1 hands it the full QP. ``active_set``: each QP
        first solved on the last one's active set (`drake_mpfc.ocp.active_set`)."""
        condensing = check_condensing(condensing)
        check_screening(screening, screening_floor)
        self.ocp = o = ocp
        self.screening, self.screening_floor = float(screening), float(screening_floor)
        self._radius = None  # per step component (ds, dq) after a solved QP
        self.screening_suspended = False
        """Every row kept until `resume_screening` (`suspend_screening`)."""
        self._full_bounds = {}  # the box bounds before screening, by id of the binding
        self.screened_rows = 0
        """Rows left out of the program as it stands."""
        self.resolves = 0
        """QPs solved again because a solution violated a row left out (a counter)."""
        self.last_iterations = 0
        """Clarabel's interior-point iterations of the last `solve`, re-solves included."""
        nx, nu, N = o.dynamics.nx, o.dynamics.nu, o.intervals
        self.nx, self.nu, self.N = nx, nu, N
        self.Dx, self.Du = o.state_scale, o.input_scale
        lo, up = o.state_bounds.lower, o.state_bounds.upper
        bounded = np.isfinite(lo) | np.isfinite(up)
        soft_mask = np.broadcast_to(np.asarray(o.soft_state_bounds, dtype=bool), (nx,))
        self.soft_states = np.flatnonzero(bounded & soft_mask)   # exact L1 penalty
        self.hard_states = np.flatnonzero(bounded & ~soft_mask)  # bounding box
        nsoft = N * self.soft_states.size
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
        self.revision = 0
        """Counts the set-ups of the program's coefficients (`set_costs`, `set_constraints`)."""
        self._eye_x = np.eye(nx)
        # The continuity rows' scaling D_x^-1 [A D_x, B D_u], made once.
        self._A_scale = self.Dx[None, :] / self.Dx[:, None]
        self._B_scale = self.Du[None, :] / self.Dx[:, None]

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
        # (refilled in place each iteration; Drake copies it)
        self._dyn_csc, self._dyn_perm = fixed_pattern(
            np.concatenate(rows), np.concatenate(cols), (N * nx, self.n_s + self.n_q))
        self.dynamics_binding = prog.AddLinearEqualityConstraint(
            self._dyn_matrix(np.zeros((N, nx, nx)), np.zeros((N, nx, nu))),
            np.zeros(N * nx), w[: self.n_s + self.n_q])
        self._init = prog.AddLinearEqualityConstraint(np.eye(nx), np.zeros(nx), ds[0])
        self._input_box = prog.AddBoundingBoxConstraint(
            np.full(self.n_q, -np.inf), np.full(self.n_q, np.inf), dq.reshape(-1))
        # State bounds at nodes 1..N (not at the measured node 0).
        b = self.soft_states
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
        if self.hard_states.size:
            self._state_box = prog.AddBoundingBoxConstraint(
                np.full(N * self.hard_states.size, -np.inf),
                np.full(N * self.hard_states.size, np.inf),
                ds[1:, self.hard_states].reshape(-1))
        # Nonlinear node constraints: one linear constraint per description.
        self.node_constraints = []
        for c in o.constraints:
            nodes = np.arange(N) if c.nodes is None else np.asarray(c.nodes)
            vars_ = np.concatenate([np.concatenate([ds[k], dq[k]]) for k in nodes])
            M = nodes.size * c.size
            A = sp.csc_matrix((M, nodes.size * m))
            binding = prog.AddLinearConstraint(A, np.full(M, -np.inf), np.full(M, np.inf),
                                               vars_)
            self._A[id(binding)] = A
            self.node_constraints.append((c, nodes, binding))
        # Terminal sets on dx_N, elastic (Sl1QP): each row gets a slack e >= 0 with cost
        # rho_e * e, so a QP linearised far from the solution stays feasible; rho_e grows
        # while a slack is needed, and a point is accepted only if the set holds.
        self.terminal_rows = []
        elastic_boxes = []
        for ts in o.terminal_sets:
            if isinstance(ts, TerminalEquality):
                e = prog.NewContinuousVariables(2 * ts.size, "e")
                A = np.hstack([np.zeros((ts.size, nx)), np.eye(ts.size), -np.eye(ts.size)])
                binding = prog.AddLinearEqualityConstraint(A, np.zeros(ts.size),
                                                           np.concatenate([ds[N], e]))
            elif isinstance(ts, TerminalEllipsoid):
                e = prog.NewContinuousVariables(1, "e")  # ||L r|| <= c + e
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
            self.terminal_rows.append((ts, binding, e, cost))
        # The elastic slacks follow w in the program's variables: one read of the solution.
        self._elastic = slice(nw, prog.num_vars())
        # Every constraint binding, whether the merit's hard part weights it (the elastic
        # and soft slacks' rows are priced by their costs), and its variables' indices;
        # the continuity rows first (their multipliers are duals[0]).
        rows = [(self.dynamics_binding, True), (self._init, False), (self._input_box, True)]
        if self._soft_rows is not None:
            rows += [(self._soft_rows, False), (self._sigma_box, False)]
        if self._state_box is not None:
            rows.append((self._state_box, True))
        rows += [(b, True) for *_, b in self.node_constraints]
        rows += [(b, True) for _, b, *_ in self.terminal_rows]
        rows += [(b, False) for b in elastic_boxes]
        self._A[id(self.dynamics_binding)] = self._dyn_csc
        self._A[id(self._init)] = np.eye(nx)
        self._rows = []
        for binding, hard in rows:
            e = binding.evaluator()
            kind = ("box" if isinstance(e, BoundingBoxConstraint) else
                    "equality" if isinstance(e, LinearEqualityConstraint) else
                    "cone" if isinstance(e, LorentzConeConstraint) else "linear")
            self._rows.append((binding, kind, hard,
                               prog.FindDecisionVariableIndices(binding.variables())))
        self._box_index = {id(b): np.asarray(idx) for b, kind, _, idx in self._rows
                           if b is self._input_box or b is self._state_box}
        if len(self._rows) != len(prog.GetAllConstraints()):
            raise AssertionError("a constraint of the QP is missing from its rows")
        self._row_index = {id(b): i for i, (b, *_) in enumerate(self._rows)}
        self.condensed = (CondensedProgram(self, condensing) if condensing > 1 and N > 1
                          else None)
        """The `CondensedProgram` (None without condensing)."""
        self.condensing_suspended = False
        """The sparse QP until `resume` (a longer solve's, `SQPOptions.condensing`)."""
        self._condensed = self.condensed  # the one in use for the current linearisation
        self._lifted = None  # (result, its lifted solution): `solution`
        self.active_set = ActiveSetGuess(self) if active_set else None
        """The `ActiveSetGuess` (None without the warm start)."""

    def _dyn_matrix(self, At, Bt):
        """The continuity rows [A_k B_k -I] in their fixed sparsity pattern."""
        data = np.concatenate([At.reshape(-1), Bt.reshape(-1), -np.ones(self.N * self.nx)])
        self._dyn_csc.data[:] = data[self._dyn_perm]
        return self._dyn_csc

    def dual_bound(self, duals):
        """Largest multiplier of the QP's hard constraints (for the merit's mu)."""
        return max((float(np.max(np.abs(lam), initial=0.0))
                    for (_, _, hard, _), lam in zip(self._rows, duals) if hard), default=0.0)

    def duals(self, result) -> list:
        """The QP's multipliers, one array per entry of ``self._rows``."""
        if self._condensed is not None:
            return self._condensed.duals(result, self.solution(result))
        return [result.GetDualSolution(binding) for binding, *_ in self._rows]

    def duals_of(self, duals, binding) -> np.ndarray:
        """The entry of ``duals`` (from `duals`) that belongs to ``binding``."""
        return duals[self._row_index[id(binding)]]

    def solution(self, result) -> np.ndarray:
        """The values of the (full) program's variables in a solved QP (a condensed
        one's lifted once per result)."""
        if self._condensed is None:
            return result.get_x_val()
        if self._lifted is None or self._lifted[0] is not result:
            self._lifted = (result, self._condensed.lift(result))
        return self._lifted[1]

    def kkt_with(self, duals) -> tuple[float, float]:
        """(stationarity, complementarity) of the OCP at the current linearisation point
        with the multipliers ``duals`` of an earlier QP; both relative to
        max(1, ||grad J||_inf) like the QP-based measure.

        Stationarity: ||grad J - sum_i A_i^T lambda_i||_inf over w (the gradient of the
        current QP's Lagrangian at d = 0, Drake's convention L = J - lambda^T (A w + b)).
        Complementarity: sum_i |lambda_i| times the distance of row i (0 at d = 0) to the
        bound its multiplier's sign says is active; lambda^T b for the cone.
        """
        gs, gN = self.gradient
        at, comp = self.rows_transposed(duals)
        grad = self._cost_gradient() - at
        gnorm = max(np.abs(gs).max(initial=0.0), np.abs(gN).max(initial=0.0), 1.0)
        return float(np.abs(grad[: self.w.size]).max(initial=0.0)) / gnorm, abs(comp) / gnorm

    def _cost_gradient(self) -> np.ndarray:
        """The QP cost's gradient at d = 0 over the program's variables (the elastic
        slacks' prices included)."""
        gs, gN = self.gradient
        nx, n_s, n_q = self.nx, self.n_s, self.n_q
        grad = np.zeros(self.prog.num_vars())
        grad[: n_s - nx] = gs[:, :nx].reshape(-1)
        grad[n_s - nx: n_s] = gN
        grad[n_s: n_s + n_q] = gs[:, nx:].reshape(-1)
        grad[n_s + n_q: self.w.size] = self.ocp.soft_penalty
        if self._elastic.stop > self._elastic.start:
            grad[self._elastic] = np.concatenate(
                [cost.evaluator().a() for *_, cost in self.terminal_rows])
        return grad

    def rows_transposed(self, duals) -> tuple[np.ndarray, float]:
        """(Σ_i A_iᵀ λ_i over the program's variables, the complementarity Σ_i of
        |λ_i| times the distance of row i (0 at d = 0) to the bound its sign says is
        active, λᵀ b for a cone) over the rows whose entry of ``duals`` is not None."""
        at = np.zeros(self.prog.num_vars())
        comp = 0.0
        for (binding, kind, _, idx), lam in zip(self._rows, duals):
            if lam is None:
                continue
            if kind == "cone":  # A w + b in K, lambda in the dual cone
                A, b = self._A[id(binding)]
                at[idx] += A.T @ lam
                comp += abs(float(lam @ b))
                continue
            at[idx] += lam if kind == "box" else self._A[id(binding)].T @ lam
            if kind != "equality":  # Drake: lambda > 0 at the lower bound, < 0 at the upper
                lo, up = self._bounds(binding)
                pos, neg = lam > 0, lam < 0
                comp -= float(lam[pos] @ lo[pos] + lam[neg] @ up[neg])
        return at, comp
    # ------------------------------------------------------------------ coefficients
    def set_costs(self, Hs, gs, HNs, gNs):
        """The QP's Hessian blocks (N, m, m), (nx, nx) and gradients, scaled
        (`NonFiniteQPDataError` where one is not finite, the program left as it was)."""
        check_finite("cost (Hessian or gradient)", Hs, gs, HNs, gNs)
        self.revision += 1
        if self._condensed is None:  # (a condensed QP reads them from here)
            for k, binding in enumerate(self._stage_costs):
                binding.evaluator().UpdateCoefficients(Hs[k], gs[k], 0.0, True)
            self._terminal_cost.evaluator().UpdateCoefficients(HNs, gNs, 0.0, True)
        self.hessian = (Hs, HNs)
        self.gradient = (gs, gNs)
        if self._condensed is not None and self._condensed.lifted:
            self._condensed.update_costs()

    def set_constraints(self, x0, s, q, Phi, A, B, rho_e: float, p_end=None) -> list:
        """Continuity, initial state, boxes, node constraints and the (elastic) terminal
        sets linearised at (s, q); returns the terminal sets' violations at s[-1].

        Every coefficient and bound is checked before it is handed to Drake
        (`NonFiniteQPDataError`); the first check covers the dynamics, the others fail after
        earlier rows were updated, and the next solve sets every row again."""
        self.revision += 1
        self._condensed = None if self.condensing_suspended else self.condensed
        o, nx = self.ocp, self.nx
        Dx, Du = self.Dx, self.Du
        check_finite("linearisation of the dynamics", Phi, A, B, s, q)
        defect = (Phi - s[1:]) / Dx
        self.linearisation = (A * self._A_scale, B * self._B_scale, defect)
        """The scaled continuity Ã (N, nx, nx), B̃ (N, nx, nu) and defects (N, nx)."""
        self._A[id(self.dynamics_binding)] = self._dyn_matrix(*self.linearisation[:2])
        if self._condensed is None:  # (a condensed QP has its own block-end rows)
            self.dynamics_binding.evaluator().UpdateCoefficients(
                self._dyn_csc, -defect.reshape(-1))
        self._set_initial_rows(x0, s[0])  # (mirrored by the condensed update below)
        ib = o.input_bounds
        self.screened_rows = 0
        radius = (None, None) if self._radius is None else self._radius
        self._set_box(self._input_box, ((ib.lower - q) / Du).reshape(-1),
                      ((ib.upper - q) / Du).reshape(-1), radius[1], self.N)

        def box_bounds(b):
            return (((o.state_bounds.lower[b] - s[1:, b]) / Dx[b]).reshape(-1),
                    ((o.state_bounds.upper[b] - s[1:, b]) / Dx[b]).reshape(-1))

        if self._soft_rows is not None:
            lo, up = box_bounds(self.soft_states)
            inf = np.full(lo.size, np.inf)
            self._soft_rows.evaluator().set_bounds(np.r_[lo, -inf], np.r_[inf, up])
        if self._state_box is not None:
            self._set_box(self._state_box, *box_bounds(self.hard_states),
                          None if radius[0] is None else radius[0][self.hard_states], self.N)
        for c, nodes, binding in self.node_constraints:
            val, cx, cu = c.fun(s[nodes], q[nodes])
            check_finite("node constraint", val, cx, cu)
            blocks = np.concatenate([cx * Dx[None, None, :], cu * Du[None, None, :]], axis=2)
            Ac = self._A[id(binding)] = sp.block_diag([sp.csc_matrix(b) for b in blocks],
                                                      format="csc")
            binding.evaluator().UpdateCoefficients(
                Ac, (c.lower[None, :] - val).reshape(-1), (c.upper[None, :] - val).reshape(-1))
        terminal = []
        for ts, binding, e, cost in self.terminal_rows:
            cost.evaluator().UpdateCoefficients(np.full(e.size, rho_e), 0.0)
            if isinstance(ts, TerminalEquality):
                gv, G = ts.evaluate(s[-1], p_end)
                check_finite("terminal constraint", gv, G)
                Ae = self._A[id(binding)] = np.hstack([G * Dx[None, :], np.eye(ts.size),
                                                       -np.eye(ts.size)])
                binding.evaluator().UpdateCoefficients(Ae, -np.asarray(gv))
                terminal.append(np.abs(np.asarray(gv, dtype=float)).reshape(-1))
            elif isinstance(ts, TerminalEllipsoid):
                r, R = ts.evaluate(s[-1], p_end)
                L, radius = ts.factor(p_end)
                check_finite("terminal constraint", r, R, L, radius)
                Aq = np.zeros((ts.size + 1, nx + 1))
                Aq[0, nx] = 1.0
                Aq[1:, :nx] = L @ R * Dx[None, :]
                Lr = L @ r
                self._A[id(binding)] = Aq, np.r_[radius, Lr]
                binding.evaluator().UpdateCoefficients(*self._A[id(binding)])
                terminal.append(np.atleast_1d(max(float(np.linalg.norm(Lr)) - radius, 0.0)))
            else:
                check_finite("terminal constraint", ts.b - ts.A @ s[-1])
                binding.evaluator().set_bounds(np.full(ts.b.size, -np.inf),
                                               ts.b - ts.A @ s[-1])
                terminal.append(np.atleast_1d(ts.violation(s[-1])))
        if self._condensed is not None:
            self._condensed.update()  # (its costs: at `set_costs`, or before the solve)
        return terminal

    def suspend_screening(self) -> bool:
        """Keep every row from the next `set_constraints` on; False if nothing changes
        (no screening, or suspended already)."""
        if not self.screening or self.screening_suspended:
            return False
        self.screening_suspended, self._radius = True, None
        return True

    def resume(self, condense: bool = True) -> None:
        """Screening again after the next solved QP; from the next `set_constraints` on
        the condensed program if there is one and ``condense``, else the sparse one."""
        self.screening_suspended = False
        self.condensing_suspended = not condense

    def _set_box(self, binding, lo, up, radius, nodes) -> None:
        """The box bounds (lo, up) of ``binding``, those further from d = 0 than
        ``radius`` (per component, tiled over ``nodes``) left out."""
        self._full_bounds[id(binding)] = (lo, up)
        if radius is not None:
            r = np.tile(radius, nodes)
            out_lo, out_up = -lo > r, up > r
            self.screened_rows += int(np.count_nonzero(out_lo & np.isfinite(lo))
                                      + np.count_nonzero(out_up & np.isfinite(up)))
            lo, up = np.where(out_lo, -np.inf, lo), np.where(out_up, np.inf, up)
        binding.evaluator().set_bounds(lo, up)

    def _bounds(self, binding):
        """(lower, upper) of a constraint binding without screening."""
        full = self._full_bounds.get(id(binding))
        if full is not None:
            return full
        e = binding.evaluator()
        return e.lower_bound(), e.upper_bound()

    def _restore_violated(self, x, everything: bool = False) -> bool:
        """Put back the rows left out that ``x`` violates (all of them with
        ``everything``); True when one was put back."""
        restored = False
        for binding in (self._input_box, self._state_box):
            if binding is None or id(binding) not in self._full_bounds:
                continue
            lo, up = self._full_bounds[id(binding)]
            e = binding.evaluator()
            cur_lo, cur_up = e.lower_bound(), e.upper_bound()
            out_lo, out_up = np.isinf(cur_lo) & np.isfinite(lo), np.isinf(cur_up) & np.isfinite(up)
            if not (out_lo.any() or out_up.any()):
                continue
            if not everything:  # (only rows left out, whose bounds are finite)
                val = x[self._box_index[id(binding)]]
                i, j = np.flatnonzero(out_lo), np.flatnonzero(out_up)
                out_lo[i] = val[i] < lo[i] + _SCREEN_MARGIN * np.maximum(1.0, np.abs(lo[i]))
                out_up[j] = val[j] > up[j] - _SCREEN_MARGIN * np.maximum(1.0, np.abs(up[j]))
            if out_lo.any() or out_up.any():
                self.screened_rows -= int(np.count_nonzero(out_lo) + np.count_nonzero(out_up))
                e.set_bounds(np.where(out_lo, lo, cur_lo), np.where(out_up, up, cur_up))
                if self._condensed is not None:
                    self._condensed.update_bounds(binding)
                restored = True
        return restored

    def set_initial_state(self, x0, s0):
        """Only the measured initial state's constraint dx_0 = (x0 - s0) / D_x (the
        feedback phase of a real-time iteration; the rest stays as set up)."""
        self._set_initial_rows(x0, s0)
        if self._condensed is not None and self._condensed.lifted:
            self._condensed.update_bounds(self._init)

    def _set_initial_rows(self, x0, s0):
        self._init.evaluator().UpdateCoefficients(self._eye_x, (x0 - s0) / self.Dx)

    # ------------------------------------------------------------------ solution
    def solve(self, solver, options):
        """Clarabel on the program as it stands; the result is kept as ``last_result``.

        With rows screened out, a solution that comes close to one of them (within
        ``_SCREEN_MARGIN``) is solved again with those rows back, and a failed solve
        with every row: the result is the full QP's."""
        prog, cp = self.prog, self._condensed
        if cp is not None:
            prog = cp.prog
            if cp.costs_lifted != cp.lifted:  # costs set before the constraints
                cp.update_costs()
        if self.active_set is not None:
            held = self.active_set.solve(prog, solver, options)
            if held is not None:
                self.last_iterations, self.last_result = held.iterations, held
                return held
        result = solver.Solve(prog, None, options)
        self.last_iterations = int(result.get_solver_details().iterations)
        for attempt in range(_SCREEN_ROUNDS + 1):
            if not self.screened_rows:
                break
            if result.is_success():
                if not self._restore_violated(self.solution(result),
                                              everything=attempt == _SCREEN_ROUNDS):
                    break
            else:
                self._restore_violated(None, everything=True)
            self.resolves += 1
            result = solver.Solve(prog, None, options)
            self.last_iterations += int(result.get_solver_details().iterations)
        if not result.is_success():
            self._radius = None  # the next QP keeps every row
        elif self.active_set is not None:
            self.active_set.learn(prog, result)
        self.last_result = result
        return result

    def step(self, result):
        """(d, elastic slack sum) of a solved QP: d = (ds (N+1, nx), dq (N, nu), sigma),
        scaled."""
        solution = self.solution(result)
        d = solution[: self.w.size]
        if self.screening and not self.screening_suspended:  # the next QP's radius
            ds = d[: self.n_s].reshape(self.N + 1, self.nx)
            dq = d[self.n_s: self.n_s + self.n_q].reshape(self.N, self.nu)
            self._radius = tuple(np.maximum(self.screening * np.abs(a).max(axis=0),
                                            self.screening_floor) for a in (ds, dq))
        return d, float(np.sum(solution[self._elastic]))

    def stationarity_from_duals(self, result) -> np.ndarray:
        """grad J - sum_i A_i^T lambda_i of the last QP at its linearisation point.

        Drake's convention: L = f - lambda^T (A w (+ b)); at the QP's solution this
        equals -H d (used by the tests to check the reported KKT residual).
        """
        if self._condensed is not None or isinstance(result, HeldGuess):
            # the full QP's, from its rows and (lifted) duals
            return self._cost_gradient() - self.rows_transposed(self.duals(result))[0]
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
