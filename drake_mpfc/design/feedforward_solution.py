"""Solutions of the minimum-time OCP (4.57): the chain's exact flow and `FeedforwardSolution`.

`chain_flow` is the exact flow of the integrator chain (4.57b) under a constant v;
`FeedforwardSolution` holds the end time, v on the grid and z at the nodes of a solution of
`drake_mpfc.design.minimum_time.MinimumTimeFeedforward` and gives z(t), x(t) = Φ(z(t)) and
u(t) = Ψ(z(t)) exactly between the grid points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from drake_mpfc.ocp.sqp import OCPSolution

if TYPE_CHECKING:
    from drake_mpfc.design.minimum_time import MinimumTimeFeedforward

__all__ = ["chain_flow", "FeedforwardSolution"]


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

