"""Problem descriptions between the OCP core and the controllers.

Each problem is data (no solver state) sharing one `Discretisation` (horizon, grid,
substeps, scaling, soft penalty), and one vocabulary of terminal sets; ``*_ocp`` turns
it into the discretised `drake_mpfc.ocp.OCP` a controller's solver is built from.
"""

from drake_mpfc.ocp.discretisation import Discretisation

from .end_penalties import (
    EndPenalty,
    PowerEndPenalty,
    SumOfEndPenalties,
    quadratic_tracking_end_penalty,
)
from .mpfc import MPFCProblem, PathErrorResidual, mpfc_ocp
from .plant_problem import PlantProblem
from .set_point import SetPointProblem, quadratic_stage_residual, set_point_ocp
from .speed_reference import (
    BrakingSpeedReference,
    SpeedReference,
    braking_speed_reference,
    tool_speed_reference,
)
from .terminal import (
    EllipsoidTerminalRegion,
    TimeVaryingTerminalRegion,
    ZeroTerminalConstraint,
    check_region,
)
from .tracking import Tracking, TrackingProblem, tracking_ocp, tracking_residual

__all__ = [
    "Discretisation", "EllipsoidTerminalRegion", "EndPenalty", "PowerEndPenalty",
    "SumOfEndPenalties", "quadratic_tracking_end_penalty", "MPFCProblem", "PathErrorResidual",
    "PlantProblem", "SetPointProblem", "TimeVaryingTerminalRegion", "Tracking",
    "TrackingProblem", "ZeroTerminalConstraint", "check_region", "mpfc_ocp",
    "quadratic_stage_residual", "set_point_ocp", "tracking_ocp", "tracking_residual",
    "SpeedReference", "tool_speed_reference", "BrakingSpeedReference",
    "braking_speed_reference",
]
