"""The status record a sampled-data controller reports for each solve."""

from __future__ import annotations

from dataclasses import dataclass

from drake_mpfc.ocp.sqp import OCPSolution, SQPStatus


@dataclass(frozen=True)
class SolverStatus:
    """What happened in one sample's optimisation.

    Controllers publish one of these on their abstract ``solver_status`` output port;
    `drake_mpfc.scenarios.base.solver_summary` aggregates a run's records. Three
    outcomes are told apart: ``success`` (solved: converged with every soft bound held),
    applied but not solved (``not success and not fallback``: e.g. a real-time iteration,
    which stops at its one iteration by design, or an iteration limit), and ``fallback``.
    """

    success: bool
    """This sample's OCP was solved (converged, soft bounds held) and its input applied."""
    fallback: bool
    """The applied input came from a fallback (shifted previous solution, the terminal
    law, or the least-violation solution of a relaxed terminal set), not from a usable
    solution of this sample's OCP."""
    iterations: int
    """SQP (or real-time) iterations spent in this sample."""
    kkt_residual: float
    """Infinity norm of the KKT residual at the returned iterate."""
    solve_time: float
    """Wall-clock time of the solve, in seconds: for a prepared real-time iteration its
    feedback phase, the time a measurement waits for."""
    message: str = ""
    """Solver or fallback diagnostics, empty when there is nothing to say."""
    converged: bool = False
    """The KKT conditions held to tolerance (possibly with a soft bound missed)."""
    outcome: SQPStatus | None = None
    """How the SQP ended (None where no solve ran)."""
    preparation_time: float = 0.0
    """Wall-clock time of a real-time iteration's preparation phase (linearisation and
    QP set-up before the measurement), in seconds; 0 for other solves."""
    soft_violation: float = 0.0
    """The largest violation of a soft state bound by the applied prediction, in the
    state's units (a KKT point of the penalised OCP may miss an unreachable soft bound:
    converged, not success; ``message`` names the state)."""

    @property
    def time_limited(self) -> bool:
        """The SQP stopped at its time limit (`SQPOptions.time_limit`)."""
        return self.outcome is SQPStatus.TIME_LIMIT

    @classmethod
    def of(cls, sol: OCPSolution, fallback: bool = False, message: str | None = None,
           preparation_time: float = 0.0):
        """The status of a sample whose input comes from ``sol``."""
        return cls(success=sol.success and not fallback, fallback=fallback,
                   iterations=sol.iterations, kkt_residual=sol.kkt_residual,
                   solve_time=sol.solve_time,
                   message=sol.message if message is None else message,
                   converged=sol.converged, outcome=sol.status,
                   preparation_time=float(preparation_time), soft_violation=sol.soft_miss)
