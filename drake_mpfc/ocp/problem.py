"""The optimal control problem as a description, independent of any controller.

    minimise   sum_k h ||r(x_k, u_k, p_k)||^2_W + E(x_N)
    subject to x_{k+1} = Phi(x_k, u_k)           multiple shooting, RK4
               x_0 = measured state
               u_k in U                           hard box
               x_k in X, k = 1..N                 box, soft (exact L1 penalty) or hard
               c_lo <= c(x_k, u_k) <= c_up        nonlinear node constraints
               x_N in terminal sets               equality, ellipsoid (SOC), polytope

on a uniform grid of N intervals of length h = T_p / N with inputs piecewise
constant per interval. This is the direct discretisation of the OCPs (2.3), (3.15),
(5.6) and (5.19); the stage cost is in weighted-residual form so that the SQP can
use a Gauss–Newton Hessian, with the residuals' own curvature added where the
description supplies it (MPFC's e = h(x) - p(theta) bends with p''(theta)).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from drake_mpfc.bounds import Box, check_psd

from .discretisation import Discretisation
from .sets import TerminalSet


@dataclass
class ResidualCost:
    """Stage cost F = ||r(x, u, p)||^2_W.

    ``residual(x, u, p)`` -> (r (N, nr), r_x (N, nr, nx), r_u (N, nr, nu)), vectorised
    over nodes (p is (N, n_p) or None). ``curvature(x, u, p, lam)``, optional, returns
    sum_i lam_i * Hessian(r_i) as blocks (H_xx, H_xu, H_uu) of shapes (N, nx, nx),
    (N, nx, nu), (N, nu, nu); the SQP adds it (projected to PSD) to Gauss–Newton.
    ``value(x, u, p)``, optional, returns r alone: the merit function of the line
    search needs no Jacobians.

    ``terminal_input()`` and ``terminal_row(x_N, r_N, r_x,N)``, optional together, for a
    description whose terminal sets read the same residual at x_N (the MPFC's terminal
    error): the SQP then evaluates the residual at the nodes and at (x_N, terminal_input())
    in one batched call and hands the last row over, instead of a second call on one node
    (where the per-call overhead is the whole cost). Not used with node parameters.
    """

    residual: Callable
    size: int
    weights: np.ndarray
    curvature: Callable | None = None
    value: Callable | None = None
    terminal_input: Callable | None = None
    terminal_row: Callable | None = None

    def __post_init__(self):
        self.weights = check_psd(self.weights, "stage cost weights", self.size)
        if self.value is None:
            self.value = lambda x, u, p: self.residual(x, u, p)[0]
        if (self.terminal_input is None) != (self.terminal_row is None):
            raise ValueError("terminal_input and terminal_row go together")


@dataclass
class TerminalCost:
    """Terminal cost (end penalty) E(x_N): ``fun(x)`` -> (value, gradient (nx,), Hessian (nx, nx));
    ``fun(x, p)`` where the OCP has terminal parameters p.

    The Hessian need not be PSD; the SQP projects it.
    """

    fun: Callable


@dataclass
class NodeConstraint:
    """lower <= c(x_k, u_k) <= upper at the nodes k in ``nodes`` (default 0..N-1).

    ``fun(x, u)`` -> (c (M, nc), c_x (M, nc, nx), c_u (M, nc, nu)), vectorised.
    """

    fun: Callable
    lower: np.ndarray
    upper: np.ndarray
    nodes: tuple[int, ...] | None = None

    def __post_init__(self):
        box = Box(self.lower, self.upper)
        self.lower, self.upper = box.lower, box.upper

    @property
    def size(self) -> int:
        return self.lower.size


@dataclass
class OCP(Discretisation):
    """Description of one discretised OCP (see the module docstring).

    ``dynamics`` is any model with nx, nu, f(x, u) and jacobians(x, u) (a plant,
    or plant and timing law stacked, the augmented system (5.17)); the grid, scaling and
    soft penalty are the `Discretisation`'s (keyword-only). Node parameters p_k
    (``n_params`` per node, e.g. a reference) enter the stage cost; terminal parameters
    (``n_terminal_params``, e.g. the end time's reference) enter the terminal sets and
    the terminal cost. Both are given to each solve: data that change between solves
    go through the solver, the description stays as built.
    """

    dynamics: object
    stage_cost: ResidualCost
    input_bounds: Box
    state_bounds: Box | None = None
    soft_state_bounds: bool | tuple[bool, ...] = True
    """Per state (or for all): bound with an exact L1 penalty (soft) or hard."""
    terminal_cost: TerminalCost | None = None
    constraints: list[NodeConstraint] = field(default_factory=list)
    terminal_sets: list[TerminalSet] = field(default_factory=list)
    n_params: int = 0
    n_terminal_params: int = 0

    def __post_init__(self):
        super().__post_init__()
        nx, nu = self.dynamics.nx, self.dynamics.nu
        if self.input_bounds.size != nu:
            raise ValueError(f"input_bounds has {self.input_bounds.size} entries, dynamics nu={nu}")
        if self.state_bounds is None:
            self.state_bounds = Box.unbounded(nx)
        if self.state_bounds.size != nx:
            raise ValueError(f"state_bounds has {self.state_bounds.size} entries, dynamics nx={nx}")
        soft = np.asarray(self.soft_state_bounds, dtype=bool)
        if soft.ndim > 1 or soft.size not in (1, nx):
            raise ValueError(f"soft_state_bounds must be a bool or {nx} bools")
        self.state_scale = self._scale(self.state_scale, nx, "state_scale")
        self.input_scale = self._scale(self.input_scale, nu, "input_scale")
        for c in self.constraints:
            if c.nodes is not None and any(not 0 <= k < self.intervals for k in c.nodes):
                raise ValueError(f"constraint nodes must lie in 0..{self.intervals - 1}")

    @staticmethod
    def _scale(s, n, name):
        s = np.ones(n) if s is None else np.asarray(s, dtype=float).reshape(-1)
        if s.size != n:
            raise ValueError(f"{name} must be {n} positive finite numbers, got {s}")
        return s


@dataclass
class StackedDynamics:
    """Two models side by side: x = (x_a, x_b), u = (u_a, u_b), e.g. plant + timing law (5.17)."""

    a: object
    b: object

    def __post_init__(self):
        self.nx = self.a.nx + self.b.nx
        self.nu = self.a.nu + self.b.nu
        self.parts = ((self.a, self.a.nx, self.a.nu), (self.b, self.b.nx, self.b.nu))
        """Decoupled subsystems: shooting integrates them one by one."""
        names = tuple(getattr(self.a, "state_names", ())) + tuple(
            getattr(self.b, "state_names", ()))
        self.state_names = names if len(names) == self.nx else ()

    def _split(self, x, u):
        return (x[..., : self.a.nx], x[..., self.a.nx:], u[..., : self.a.nu], u[..., self.a.nu:])

    def f(self, x, u):
        xa, xb, ua, ub = self._split(np.asarray(x, float), np.asarray(u, float))
        return np.concatenate([self.a.f(xa, ua), self.b.f(xb, ub)], axis=-1)

    def jacobians(self, x, u):
        return self.linearize(x, u)[1:]

    def linearize(self, x, u):
        """(f, A, B) of the stacked model, each part linearised once."""
        from .shooting import linearize

        xa, xb, ua, ub = self._split(np.asarray(x, float), np.asarray(u, float))
        fa, Aa, Ba = linearize(self.a, xa, ua)
        fb, Ab, Bb = linearize(self.b, xb, ub)
        lead = np.broadcast_shapes(Aa.shape[:-2], Ab.shape[:-2])
        A = np.zeros(lead + (self.nx, self.nx))
        B = np.zeros(lead + (self.nx, self.nu))
        na, ma = self.a.nx, self.a.nu
        A[..., :na, :na] = Aa
        A[..., na:, na:] = Ab
        B[..., :na, :ma] = Ba
        B[..., na:, ma:] = Bb
        f = np.concatenate([np.broadcast_to(fa, lead + (na,)),
                            np.broadcast_to(fb, lead + (self.b.nx,))], axis=-1)
        return f, A, B
