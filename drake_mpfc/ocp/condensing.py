"""Partial condensing of the SQP's QP: the states inside blocks of intervals eliminated.

The QP of `drake_mpfc.ocp.qp` has the scaled steps (ds_0..ds_N, dq_0..dq_{N-1}) and the
continuity rows ds_{i+1} = Ã_i ds_i + B̃_i dq_i + r_i (r_i the scaled defect). Cut the
horizon into blocks of M intervals, the nodes k0 = 0, M, 2M, ... and N kept. Inside a
block every state is an affine function of the block's variables z_b = (ds_k0,
dq_k0..dq_{k1-1}),

    ds_j = T_j z_b + c_j,   T_{j+1} = Ã_j T_j + [0 .. B̃_j .. 0],   c_{j+1} = Ã_j c_j + r_j,

(T_k0 = [I 0], c_k0 = 0), so the full step is d = Z z + z0 in the reduced variables z (the
kept states, every input, the slacks). Each row of the full QP becomes a row in z (A Z,
its bounds shifted by A z0), the stage costs of a block one dense quadratic in z_b, and
of the continuity rows only the block ends stay. Clarabel then sees about 1/M of the
states and continuity rows (partial condensing: Axehill, "Controlling the level of
sparsity in MPC", Systems & Control Letters 76, 2015); the state bounds inside a block
become rows over its block, so moderate blocks (2-4) are the fast ones.

The answer is the full QP's: d is lifted back, and the multipliers of the eliminated
continuity rows follow from stationarity in ds_j (Drake's convention L = J - λᵀ(A w - b)),

    λ_{j-1} = -(H d + g)_{ds_j} + Ã_jᵀ λ_j + (Σ_r A_rᵀ λ_r)_{ds_j},

backwards from the block end, whose reduced row carries λ_{k1-1}.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from pydrake.solvers import MathematicalProgram


def fixed_pattern(rows, cols, shape, fmt: str = "csc"):
    """(a sparse matrix (``fmt`` "csc" or "csr") with entries at (rows, cols), the
    permutation from that entry order to the matrix's data order), so that its data can
    be refilled in place, ``m.data[:] = values[order]``, each iteration."""
    order = np.lexsort((rows, cols) if fmt == "csc" else (cols, rows))
    make = sp.csc_matrix if fmt == "csc" else sp.csr_matrix
    m = make((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
    if not np.array_equal(m.data.astype(int) - 1, order):
        raise AssertionError("sparsity pattern has duplicate entries")
    return m, order


class CondensedProgram:
    """The reduced program of a `QPSubproblem` (``qp``), its coefficients mirrored from
    the full program's by `update`, its solution lifted back by `lift` and `duals`."""

    def __init__(self, qp, block: int):
        if int(block) != block or block < 2:
            raise ValueError(f"a condensing block needs at least 2 intervals, got {block}")
        self.qp = qp
        N, nx, nu = qp.N, qp.nx, qp.nu
        self.block = M = int(min(block, N))
        self.starts = np.arange(0, N, M)                       # k0 of each block
        self.lengths = np.minimum(self.starts + M, N) - self.starts
        nb = self.starts.size
        kept = np.r_[self.starts, N]
        full = qp.prog
        self._n_full = n_full = full.num_vars()
        # Reduced variables: the kept states, then every other variable of the full
        # program (inputs, slacks, elastic slacks) in its order.
        state_cols = (kept[:, None] * nx + np.arange(nx)).reshape(-1)
        rest = np.arange(qp.n_s, n_full)
        self.n_red = state_cols.size + rest.size
        self.red_of_full = np.full(n_full, -1)
        self.red_of_full[state_cols] = np.arange(state_cols.size)
        self.red_of_full[rest] = state_cols.size + np.arange(rest.size)
        self._kept_index = {int(k): i for i, k in enumerate(kept)}
        nz = nx + M * nu
        self._block_vars = [np.r_[self._red_state(k0), self.red_of_full[
            qp.n_s + np.arange(k0 * nu, (k0 + L) * nu)]]
            for k0, L in zip(self.starts, self.lengths)]
        # The interval of (block, step i) and a mask of the padded ones (last block).
        self._interval = np.minimum(self.starts[:, None] + np.arange(M), N - 1)
        self._real = np.arange(M)[None, :] < self.lengths[:, None]
        # Selector of dq_{k0+i} among z_b's columns.
        self._S = np.zeros((M, nu, nz))
        for i in range(M):
            self._S[i, :, nx + i * nu: nx + (i + 1) * nu] = np.eye(nu)

        # Z's pattern: the identity on kept variables, then T_j of the eliminated states.
        keep = np.flatnonzero(self.red_of_full >= 0)
        rows, cols, src = [keep], [self.red_of_full[keep]], [np.full(keep.size, -1)]
        z0_rows, z0_src = [], []
        T_index = np.arange(nb * (M + 1) * nx * nz).reshape(nb, M + 1, nx, nz)
        c_index = np.arange(nb * (M + 1) * nx).reshape(nb, M + 1, nx)
        for b, (k0, L, cz) in enumerate(zip(self.starts, self.lengths, self._block_vars)):
            for i in range(1, L):
                rr = (k0 + i) * nx + np.arange(nx)
                rows.append(np.repeat(rr, cz.size))
                cols.append(np.tile(cz, nx))
                src.append(T_index[b, i, :, : cz.size].reshape(-1))
                z0_rows.append(rr)
                z0_src.append(c_index[b, i])
        rows, cols, src = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
        self.Z, order = fixed_pattern(rows, cols, (n_full, self.n_red), "csr")
        self._Z_src = src[order]
        self._z0_rows = np.concatenate(z0_rows) if z0_rows else np.zeros(0, int)
        self._z0_src = np.concatenate(z0_src) if z0_src else np.zeros(0, int)
        self.z0 = np.zeros(n_full)
        # The block-end continuity rows [T_k1] z_b - ds_k1 = -c_k1.
        rows, cols, src = [], [], []
        for b, (k0, L, cz) in enumerate(zip(self.starts, self.lengths, self._block_vars)):
            rr = b * nx + np.arange(nx)
            rows += [np.repeat(rr, cz.size), rr]
            cols += [np.tile(cz, nx), self._red_state(k0 + L)]
            src += [T_index[b, L, :, : cz.size].reshape(-1), np.full(nx, -1)]
        rows, cols, src = np.concatenate(rows), np.concatenate(cols), np.concatenate(src)
        self._dyn_A, order = fixed_pattern(rows, cols, (nb * nx, self.n_red))
        self._dyn_src = src[order]
        self._end_c = c_index[np.arange(nb), self.lengths].reshape(-1)

        prog = self.prog = MathematicalProgram()
        z = self.z = prog.NewContinuousVariables(self.n_red, "z")
        self._block_costs = [prog.AddQuadraticCost(np.eye(v.size), np.zeros(v.size), z[v],
                                                   is_convex=True) for v in self._block_vars]
        self._terminal_cost = prog.AddQuadraticCost(np.eye(nx), np.zeros(nx),
                                                    z[self._red_state(N)], is_convex=True)
        self._linear_costs = []  # the soft and elastic slacks' (kept variables)
        for cost in full.linear_costs():
            idx = self.red_of_full[full.FindDecisionVariableIndices(cost.variables())]
            e = cost.evaluator()
            self._linear_costs.append((cost, prog.AddLinearCost(e.a(), e.b(), z[idx])))
        # One reduced binding per full constraint binding, over all reduced variables.
        elim = np.zeros(n_full, bool)
        elim[: qp.n_s] = self.red_of_full[: qp.n_s] < 0
        self._rows = []
        for binding, kind, _, idx in qp._rows:
            idx = np.asarray(idx)
            if binding is qp.dynamics_binding:
                red = self._dyn = prog.AddLinearEqualityConstraint(
                    self._dyn_A, np.zeros(nb * nx), z)
            elif kind == "cone":
                m = binding.evaluator().A().shape[0]
                red = prog.AddLorentzConeConstraint(np.zeros((m, self.n_red)), np.zeros(m), z)
            elif kind == "equality":
                m = len(binding.evaluator().lower_bound())
                red = prog.AddLinearEqualityConstraint(sp.csc_matrix((m, self.n_red)),
                                                       np.zeros(m), z)
            else:
                m = len(binding.evaluator().lower_bound())
                red = prog.AddLinearConstraint(sp.csc_matrix((m, self.n_red)),
                                               np.full(m, -np.inf), np.full(m, np.inf), z)
            # A row set touches an eliminated state when one of its variables is one.
            self._rows.append([binding, kind, idx, red, bool(elim[idx].any()), None, None])
        self._T = self._c = None
        self._Z_rows = {}  # patterns of row selections of Z (`_rows_of_Z`)
        self.lifted = 0
        """Counts `update`s (the map's revision)."""
        self.costs_lifted = -1
        """The revision of the map the costs were last condensed with."""

    def _red_state(self, k: int) -> np.ndarray:
        return self._kept_index[int(k)] * self.qp.nx + np.arange(self.qp.nx)

    # ------------------------------------------------------------------ updates
    def _block_maps(self, At, Bt, r):
        """T (nb, M+1, nx, nz) and c (nb, M+1, nx) of every block, all blocks at once
        (the last one's padding steps have Ã = I, B̃ = 0, r = 0)."""
        nx, nu, M = self.qp.nx, self.qp.nu, self.block
        nb = self.starts.size
        A, B, rr = At[self._interval], Bt[self._interval], r[self._interval]
        pad = ~self._real
        A[pad], B[pad], rr[pad] = np.eye(nx), 0.0, 0.0
        T = np.zeros((nb, M + 1, nx, nx + M * nu))
        c = np.zeros((nb, M + 1, nx))
        T[:, 0, :, :nx] = np.eye(nx)
        for i in range(M):
            T[:, i + 1] = A[:, i] @ T[:, i]
            T[:, i + 1, :, nx + i * nu: nx + (i + 1) * nu] += B[:, i]
            c[:, i + 1] = np.einsum("bij,bj->bi", A[:, i], c[:, i]) + rr[:, i]
        return T, c

    def update(self) -> None:
        """The map d = Z z + z0 and every row of the reduced program from the full QP's
        linearisation (`QPSubproblem.linearisation`) and rows as they stand; the costs
        follow in `update_costs`."""
        qp = self.qp
        T, c = self._T, self._c = self._block_maps(*qp.linearisation)
        Tf, cf = np.r_[T.reshape(-1), 1.0], np.r_[c.reshape(-1), 0.0]
        self.Z.data[:] = Tf[self._Z_src]
        self.z0[self._z0_rows] = cf[self._z0_src]
        self._dyn_A.data[:] = np.r_[T.reshape(-1), -1.0][self._dyn_src]
        self._dyn.evaluator().UpdateCoefficients(self._dyn_A, -cf[self._end_c])
        for row in self._rows:
            if row[0] is not qp.dynamics_binding:
                self._mirror(row)
        self.lifted += 1

    def _mirror(self, row, bounds_only: bool = False) -> None:
        """One full binding's rows into its reduced binding: A Z over z, bounds - A z0."""
        binding, kind, idx, red, touches, A_red, source = row
        full_A = self.qp._A.get(id(binding))
        if not bounds_only and (touches or A_red is None or full_A is not source):
            if kind == "box":
                A_red = self._rows_of_Z(idx) if touches else _columns(
                    sp.identity(idx.size, format="coo"), self.red_of_full[idx], self.n_red)
            elif kind == "cone":
                A, _ = full_A
                A_red = np.zeros((A.shape[0], self.n_red))
                A_red[:, self.red_of_full[idx]] = A
            elif touches:
                A_red = (_columns(sp.coo_matrix(full_A), idx, self._n_full) @ self.Z).tocsc()
            else:
                A_red = _columns(sp.coo_matrix(full_A), self.red_of_full[idx], self.n_red)
            row[5], row[6] = A_red, full_A
        A_red = row[5]
        if kind == "cone":
            A, b = full_A
            red.evaluator().UpdateCoefficients(A_red, b + A @ self.z0[idx])
            return
        e = binding.evaluator()
        lo, up = e.lower_bound(), e.upper_bound()
        if touches:
            shift = (self.z0[idx] if kind == "box" else
                     sp.coo_matrix(full_A) @ self.z0[idx])
            lo, up = lo - shift, up - shift
        if kind == "equality":
            red.evaluator().UpdateCoefficients(A_red, lo)
        elif bounds_only:
            red.evaluator().set_bounds(lo, up)
        else:
            red.evaluator().UpdateCoefficients(A_red, lo, up)

    def _rows_of_Z(self, idx):
        """Z[idx] as CSC, its pattern found once and refilled from Z's data."""
        cached = self._Z_rows.get(idx.tobytes())
        if cached is None:
            positions = self.Z.copy()
            positions.data = np.arange(1, positions.nnz + 1, dtype=float)  # (none is 0)
            sub = positions[idx].tocsc()
            cached = self._Z_rows[idx.tobytes()] = (sub, sub.data.astype(int) - 1)
        sub, where = cached
        sub.data = self.Z.data[where]  # (Drake copies what it is given)
        return sub

    def update_costs(self) -> None:
        """Each block's ½ z_bᵀ (Σ_j T̂_jᵀ H_j T̂_j) z_b + (Σ_j T̂_jᵀ (H_j o_j + g_j))ᵀ z_b with
        (ds_j, dq_j) = T̂_j z_b + o_j, o_j = (c_j, 0); the terminal and linear costs."""
        qp, nu = self.qp, self.qp.nu
        (Hs, HN), (gs, gN) = qp.hessian, qp.gradient
        T, c = self._T, self._c
        H = np.where(self._real[..., None, None], Hs[self._interval], 0.0)
        g = np.where(self._real[..., None], gs[self._interval], 0.0)
        Tn = np.concatenate([T[:, :-1], np.broadcast_to(self._S, (T.shape[0],) + self._S.shape)],
                            axis=2)                                  # (nb, M, m, nz)
        o = np.concatenate([c[:, :-1], np.zeros(c.shape[:1] + (self.block, nu))], axis=2)
        TnT = Tn.swapaxes(-1, -2)
        Q = (TnT @ H @ Tn).sum(axis=1)
        b = (TnT @ ((H @ o[..., None])[..., 0] + g)[..., None])[..., 0].sum(axis=1)
        for k, (v, cost) in enumerate(zip(self._block_vars, self._block_costs)):
            n = v.size
            Qk = Q[k, :n, :n]
            cost.evaluator().UpdateCoefficients(0.5 * (Qk + Qk.T), b[k, :n], 0.0, True)
        self._terminal_cost.evaluator().UpdateCoefficients(HN, gN, 0.0, True)
        for full, red in self._linear_costs:
            red.evaluator().UpdateCoefficients(full.evaluator().a(), full.evaluator().b())
        self.costs_lifted = self.lifted

    def update_bounds(self, binding) -> None:
        """The reduced bounds of ``binding`` after its full ones changed (screened rows put
        back; the measured initial state of a feedback)."""
        for row in self._rows:
            if row[0] is binding:
                self._mirror(row, bounds_only=True)
                return

    # ------------------------------------------------------------------ solution
    def lift(self, result) -> np.ndarray:
        """The full program's variables of a reduced solution, d = Z z + z0."""
        return self.Z @ result.get_x_val() + self.z0

    def duals(self, result, d_full) -> list:
        """The full QP's multipliers (one array per ``qp._rows`` entry) of a reduced
        solution; those of the eliminated continuity rows by the backward recursion."""
        qp, nx, nu, N = self.qp, self.qp.nx, self.qp.nu, self.qp.N
        out = [None if binding is qp.dynamics_binding else
               np.asarray(result.GetDualSolution(red)) for binding, _, _, red, *_ in self._rows]
        v = qp.rows_transposed(out)[0]
        (Hs, _), (gs, _) = qp.hessian, qp.gradient
        ds = d_full[: qp.n_s].reshape(N + 1, nx)
        dq = d_full[qp.n_s: qp.n_s + qp.n_q].reshape(N, nu)
        grad = np.einsum("kij,kj->ki", Hs[:, :nx], np.concatenate([ds[:N], dq], axis=1)) \
            + gs[:, :nx]
        At = qp.linearisation[0]
        lam = np.zeros((N, nx))
        block_end = np.asarray(result.GetDualSolution(self._dyn)).reshape(-1, nx)
        vs = v[: qp.n_s].reshape(N + 1, nx)
        for b, (k0, L) in enumerate(zip(self.starts, self.lengths)):
            lam[k0 + L - 1] = block_end[b]
            for j in range(k0 + L - 1, k0, -1):
                lam[j - 1] = -grad[j] + At[j].T @ lam[j] + vs[j]
        out[0] = lam.reshape(-1)
        return out


def _columns(A, cols, n):
    """The COO matrix ``A`` with its columns moved to ``cols`` among ``n``, as CSC."""
    return sp.csc_matrix((A.data, (A.row, np.asarray(cols)[A.col])), shape=(A.shape[0], n))

