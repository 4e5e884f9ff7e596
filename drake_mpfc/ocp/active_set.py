"""An active-set warm start for the QP handed to Clarabel (`SQPOptions.active_set`).

Clarabel is an interior-point method: it takes no warm start, and Drake sets it up anew for
each Solve. What a QP solved before can hand the next one is its active set. The guess:
the rows active there fixed at their bound in one linear equality, every other inequality
row left out (bounds ±inf, which Drake does not pass on), a second-order cone (a terminal
ellipsoid) left out where it was inactive and kept where it was active. Without a cone the
guess is an equality QP, which Clarabel solves with one KKT factorisation and no
interior-point iteration; with a cone, with fewer rows and fewer iterations.

The QP is strictly convex, so a point that satisfies its KKT conditions is its minimiser:
the guess's solution is the QP's own when every row it left out holds (to `_MARGIN`,
relative, the screening's margin) and the multipliers of the rows it fixed have the sign
of their bound (Drake's convention: λ ≥ 0 at a lower bound, λ ≤ 0 at an upper one). Where
not, the rows of the wrong sign are released, the violated ones fixed, and the guess solved
again (a primal-dual active-set step: Hintermüller, Ito, Kunisch, SIAM J. Optim. 13, 2003),
at most `_ROUNDS` times; then the interior-point solve of the full QP decides, and its
active set (a multiplier larger than the row's distance to its bound) seeds the next
guess. A held guess hands its own active set on, so that rows active together whose
multipliers are not unique (the robot's terminal rows at its path's end) are released
once, not at every QP. A new sample's QP gets the last sample's active set as it
stands, not moved along the horizon with the grid: on the car's grid (one interval a
sample) moving it held more of the real-time iteration's guesses (232 against 200 of
290) but took more rounds (529 against 412) and more time.

The rows are those of the program Clarabel is handed (the sparse QP's or the condensed
one's, `drake_mpfc.ocp.condensing`); the check is the full QP's, on the lifted solution
against the bounds before screening.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import SolutionResult

_MARGIN = 1e-9
"""A row left out that the guess's solution violates by more than this (relative to
max(1, |bound|)) is fixed in the next round."""
_SIGN = 1e-9
"""A fixed row's multiplier of the wrong sign beyond this (relative to max(1, max |λ|))
is released in the next round."""
_ROUNDS = 2
"""Equality QPs per guess before the interior-point solve decides."""
_CONE_ACTIVE = 1e-6
"""A cone value t - ||v|| below this (relative to max(1, |t|)) counts as active."""


class HeldGuess:
    """The Drake result of a guess that held, with the full QP's multipliers: those of the
    fixed rows from the guess's equality, 0 for the rows and cones left out."""

    def __init__(self, result, duals: dict):
        self._result, self._duals = result, duals
        self.iterations = int(result.get_solver_details().iterations)
        """Clarabel's interior-point iterations of the guess's rounds."""

    def get_x_val(self):
        return self._result.get_x_val()

    def is_success(self) -> bool:
        return True

    def get_solution_result(self):
        return SolutionResult.kSolutionFound

    def get_solver_details(self):
        return self._result.get_solver_details()

    def GetDualSolution(self, binding):  # noqa: N802 (Drake's name)
        dual = self._duals.get(id(binding))
        return self._result.GetDualSolution(binding) if dual is None else dual


@dataclass(eq=False)
class _Entry:
    """An inequality binding of the program Clarabel is handed, beside its full QP's."""

    cone: bool
    binding: object
    """The binding in the handed program."""
    idx: np.ndarray
    """Its variables' indices there."""
    full: object
    """The full QP's binding (the same one without condensing)."""
    full_kind: str
    """Its kind in the full QP ("box", "linear" or "cone")."""
    full_idx: np.ndarray
    """Its variables' indices in the full QP."""
    condensed_row: list | None
    """The condensed program's row of it (`CondensedProgram._rows`), None without."""
    evaluator: object
    size: int
    """Its rows (a cone's: the dimension of its cone)."""


class ActiveSetGuess:
    """The active-set warm start of one `QPSubproblem`'s programs."""

    def __init__(self, qp):
        self.qp = qp
        self._guess = None  # (program, [row states (-1, 0, +1) per rows entry | cone bool])
        self._layouts = {}
        self._inf = {}
        self.tried = 0
        """QPs a guess was tried on (counters, for the benchmarks and tests)."""
        self.held = 0
        """QPs whose guess held (no interior-point solve of the full QP)."""
        self.rounds = 0
        """Equality QPs solved in all."""

    # ------------------------------------------------------------------ layout
    def _layout(self, prog):
        """The `_Entry` of every inequality binding of ``prog`` and prog's variables."""
        layout = self._layouts.get(id(prog))
        if layout is None:
            qp, cp = self.qp, self.qp._condensed
            condensed = cp is not None and prog is cp.prog
            rows = cp._rows if condensed else [None] * len(qp._rows)
            entries = []
            for (full, kind, _, idx), row in zip(qp._rows, rows):
                if kind == "equality":
                    continue
                binding = row[3] if condensed else full
                e = binding.evaluator()
                entries.append(_Entry(
                    cone=kind == "cone", binding=binding,
                    idx=np.arange(cp.n_red) if condensed else np.asarray(idx), full=full,
                    full_kind=kind, full_idx=np.asarray(idx), condensed_row=row, evaluator=e,
                    size=e.A().shape[0] if kind == "cone" else len(e.lower_bound())))
            layout = self._layouts[id(prog)] = (entries, prog.decision_variables())
        return layout

    def _matrix(self, entry):
        """The current A of a rows entry over its variables in its program (None: the
        identity of a box)."""
        if entry.condensed_row is not None:
            return entry.condensed_row[5]  # (the condensed row, `CondensedProgram._mirror`)
        return None if entry.full_kind == "box" else self.qp._A[id(entry.full)]

    def _free(self, size: int) -> np.ndarray:
        """+inf bounds of ``size`` rows (made once per size)."""
        free = self._inf.get(size)
        if free is None:
            free = self._inf[size] = np.full(size, np.inf)
        return free

    # ------------------------------------------------------------------ learning
    def learn(self, prog, result) -> None:
        """The active set of an interior-point solution of ``prog``: the next guess."""
        entries, _ = self._layout(prog)
        x = result.get_x_val()
        states = []
        for entry in entries:
            e, idx = entry.evaluator, entry.idx
            if entry.cone:
                states.append(_cone_gap(e.A() @ x[idx] + e.b()) < _CONE_ACTIVE)
                continue
            A = self._matrix(entry)
            v = x[idx] if A is None else A @ x[idx]
            lam = np.asarray(result.GetDualSolution(entry.binding))
            lo, up = e.lower_bound(), e.upper_bound()
            states.append(np.where(np.isfinite(lo) & (lam > np.maximum(v - lo, 0.0)), -1,
                                   np.where(np.isfinite(up) & (-lam > np.maximum(up - v, 0.0)),
                                            1, 0)))
        self._guess = (prog, states)

    # ------------------------------------------------------------------ solve
    def solve(self, prog, solver, options):
        """A `HeldGuess` of ``prog`` from the last active set, or None where no guess
        holds within `_ROUNDS` (the program left as it was)."""
        if self._guess is None or self._guess[0] is not prog:
            return None
        self.tried += 1
        states = [s.copy() if isinstance(s, np.ndarray) else s for s in self._guess[1]]
        iterations = 0
        for _ in range(_ROUNDS):
            self.rounds += 1
            outcome = self.solve_round(prog, solver, options, states)
            if outcome is None:
                break
            result, states, held = outcome
            iterations += result.iterations
            if held:
                self.held += 1
                self._guess = (prog, states)
                result.iterations = iterations
                return result
        self._guess = None
        return None

    @property
    def guess(self):
        """(program, the active set per `_Entry` of it: -1 / +1 per row at its lower /
        upper bound and 0, a bool per cone) the next QP is first solved on, or None."""
        return self._guess

    def solve_round(self, prog, solver, options, states):
        """One equality QP on the active set ``states`` (`guess`'s): (its `HeldGuess`, the
        next round's states, whether the guess held), or None if Clarabel failed or a row
        to fix was screened out of the program. The program is left as it was."""
        entries, variables = self._layout(prog)
        fixed, saved, removed = [], [], []
        rows, cols, vals, rhs = [], [], [], []
        n = 0
        for entry, s in zip(entries, states):
            if entry.cone:
                if not s:
                    removed.append(entry.binding)
                fixed.append(None)
                continue
            e = entry.evaluator
            lo, up = e.lower_bound().copy(), e.upper_bound().copy()
            at = np.flatnonzero(s)
            if at.size:
                bound = np.where(s[at] == -1, lo[at], up[at])
                finite = np.isfinite(bound)
                at, bound = at[finite], bound[finite]
            if at.size:
                r, c, v = _rows_of(self._matrix(entry), at)
                rows.append(r + n)
                cols.append(entry.idx[c])
                vals.append(v)
                rhs.append(bound)
                n += at.size
            fixed.append(at)
            if np.isfinite(lo).any() or np.isfinite(up).any():
                saved.append((e, lo, up))
        equality = None
        try:
            for e, lo, up in saved:
                free = self._free(lo.size)
                e.set_bounds(-free, free)
            for binding in removed:
                prog.RemoveConstraint(binding)
            if n:
                # Dense over the variables the fixed rows touch (few): Drake converts each
                # variable, and a small dense matrix is quicker to build than a sparse one.
                cols = np.concatenate(cols)
                touched, cols = np.unique(cols, return_inverse=True)
                A_fixed = np.zeros((n, touched.size))
                A_fixed[np.concatenate(rows), cols] = np.concatenate(vals)
                equality = prog.AddLinearEqualityConstraint(A_fixed, np.concatenate(rhs),
                                                            variables[touched])
            result = solver.Solve(prog, None, options)
        finally:
            if equality is not None:
                prog.RemoveConstraint(equality)
            for binding in removed:
                prog.AddConstraint(binding)
            for e, lo, up in saved:
                e.set_bounds(lo, up)
        if not result.is_success():
            return None
        lam = (np.asarray(result.GetDualSolution(equality)) if equality is not None
               else np.zeros(0))
        tol = _SIGN * max(1.0, float(np.abs(lam).max(initial=0.0)))
        duals, nxt, held, offset = {}, [], True, 0
        for entry, s, at in zip(entries, states, fixed):
            if entry.cone:
                if not s:
                    duals[id(entry.binding)] = np.zeros(entry.size)
                nxt.append(s)
                continue
            dual, s_next = np.zeros(s.size), np.zeros_like(s)
            if at.size:
                mult = lam[offset: offset + at.size]
                offset += at.size
                dual[at] = mult
                side = s[at]
                # Released: a multiplier of the wrong sign (λ >= 0 at a lower bound).
                right = np.where(side == -1, mult >= -tol, mult <= tol)
                s_next[at] = np.where(right, side, 0)
                held = held and bool(right.all())
            duals[id(entry.binding)] = dual
            nxt.append(s_next)
        # Every row and cone of the full QP at the lifted solution, its bounds unscreened.
        guess = HeldGuess(result, duals)
        violated = self._violations(self.qp.solution(guess), entries, states)
        for i, rows in violated.items():
            held = False
            if isinstance(rows, bool):
                nxt[i] = True
                continue
            e = entries[i].evaluator
            lo, up = e.lower_bound(), e.upper_bound()
            below, above = rows
            if (below & ~np.isfinite(lo)).any() or (above & ~np.isfinite(up)).any():
                return None  # screened out of the program: the full solve puts it back
            nxt[i] = np.where(below, -1, np.where(above, 1, nxt[i]))
        return guess, nxt, held

    def _violations(self, d, entries, states) -> dict:
        """{entry index: (rows below, rows above) | True for a cone} of the full QP's rows
        and cones left out that the full step d violates."""
        qp, out = self.qp, {}
        for i, (entry, s) in enumerate(zip(entries, states)):
            full, idx = entry.full, entry.full_idx
            if entry.cone:
                A, b = qp._A[id(full)]
                if not s and _cone_gap(A @ d[idx] + b) < -_MARGIN:
                    out[i] = True
                continue
            v = d[idx] if entry.full_kind == "box" else qp._A[id(full)] @ d[idx]
            lo, up = qp._bounds(full)
            below = v < lo - _MARGIN * np.maximum(1.0, np.abs(lo))
            above = v > up + _MARGIN * np.maximum(1.0, np.abs(up))
            if below.any() or above.any():
                out[i] = (below, above)
        return out


def _cone_gap(v) -> float:
    """t - ||v|| of a cone value (t, v), relative to max(1, |t|)."""
    return float(v[0] - np.linalg.norm(v[1:])) / max(1.0, abs(float(v[0])))


def _rows_of(A, at):
    """(row among ``at``, column, value) of the entries of the rows ``at`` of ``A`` (None:
    the identity; dense or sparse), without building a matrix."""
    if A is None:
        return np.arange(at.size), at, np.ones(at.size)
    if not sp.issparse(A):
        r, c = np.nonzero(A[at])
        return r, c, A[at][r, c]
    if A.format == "csc":  # (a condensed row's: its entries in the rows at, no conversion)
        position = np.full(A.shape[0], -1)
        position[at] = np.arange(at.size)
        where = position[A.indices]
        hit = where >= 0
        cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))[hit]
        return where[hit], cols, A.data[hit]
    if A.format != "csr":
        A = A.tocsr()
    starts, counts = A.indptr[at], A.indptr[at + 1] - A.indptr[at]
    first = np.cumsum(counts) - counts
    pos = np.repeat(starts - first, counts) + np.arange(counts.sum())
    return np.repeat(np.arange(at.size), counts), A.indices[pos], A.data[pos]
