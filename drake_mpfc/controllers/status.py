"""The status record a sampled-data controller reports for each solve."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SolverStatus:
    """What happened in one sample's optimisation.

    Controllers publish one of these on their abstract ``solver_status`` output port;
    `drake_mpfc.scenarios.base.solver_summary` aggregates a run's records.
    """

    success: bool
    """The OCP was solved to the requested tolerance."""
    fallback: bool
    """The applied input came from a fallback (shifted previous solution or the
    terminal law), not from this sample's solution."""
    iterations: int
    """SQP (or real-time) iterations spent in this sample."""
    kkt_residual: float
    """Infinity norm of the KKT residual at the returned iterate."""
    solve_time: float
    """Wall-clock time of the solve, in seconds."""
    message: str = ""
    """Solver or fallback diagnostics, empty when there is nothing to say."""
