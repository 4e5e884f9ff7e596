"""drake_mpfc: model predictive path-following control (MPFC) on Drake.

``import drake_mpfc as dm`` gives the names a diagram script needs, e.g. ``dm.MPFC``,
``dm.MPFCProblem``, ``dm.SplinePath``, ``dm.FirstOrderTimingLaw``, ``dm.TimingLawSystem``,
``dm.Box``, ``dm.SymbolicPlantModel`` (a plant of your own, from expressions),
``dm.LogLoop`` (the loggers of any closed loop); each
subpackage re-exports its public names (`drake_mpfc.paths`,
`drake_mpfc.timing`, `drake_mpfc.plants`, `drake_mpfc.ocp`, `drake_mpfc.problems`,
`drake_mpfc.controllers`, `drake_mpfc.design`, `drake_mpfc.scenarios`, `drake_mpfc.viz`).
The names load on first use, so importing a low module (say `drake_mpfc.bounds`) does not
load the controllers.
"""

from __future__ import annotations

import importlib

_PUBLIC = {
    # bounds and paths
    "Box": "drake_mpfc.bounds",
    "Path": "drake_mpfc.paths",
    "FunctionPath": "drake_mpfc.paths",
    "SplinePath": "drake_mpfc.paths",
    # timing laws
    "TimingLaw": "drake_mpfc.timing",
    "FirstOrderTimingLaw": "drake_mpfc.timing",
    "IntegratorChainTimingLaw": "drake_mpfc.timing",
    "TimingLawSystem": "drake_mpfc.timing",
    # plants
    "PlantModel": "drake_mpfc.plants",
    "PlantSystem": "drake_mpfc.plants",
    "SymbolicPlantModel": "drake_mpfc.plants",
    "InputDisturbanceModel": "drake_mpfc.plants",
    # the OCP core
    "SQPOptions": "drake_mpfc.ocp",
    "SQPStatus": "drake_mpfc.ocp",
    "Hessian": "drake_mpfc.ocp",
    # problems
    "Discretisation": "drake_mpfc.problems",
    "MPFCProblem": "drake_mpfc.problems",
    "TrackingProblem": "drake_mpfc.problems",
    "SetPointProblem": "drake_mpfc.problems",
    "Tracking": "drake_mpfc.problems",
    "ZeroTerminalConstraint": "drake_mpfc.problems",
    "EllipsoidTerminalRegion": "drake_mpfc.problems",
    "TimeVaryingTerminalRegion": "drake_mpfc.problems",
    "EndPenalty": "drake_mpfc.problems",
    "PowerEndPenalty": "drake_mpfc.problems",
    "SumOfEndPenalties": "drake_mpfc.problems",
    # controllers
    "MPFC": "drake_mpfc.controllers",
    "TrackingNMPC": "drake_mpfc.controllers",
    "SetPointNMPC": "drake_mpfc.controllers",
    "Decision": "drake_mpfc.controllers",
    "SolverStatus": "drake_mpfc.controllers",
    "DecisionLogger": "drake_mpfc.controllers",
    "LogLoop": "drake_mpfc.controllers",
    "LoopLog": "drake_mpfc.controllers",
    "DisturbanceEstimator": "drake_mpfc.controllers",
}

__all__ = sorted(_PUBLIC)


_SUBPACKAGES = ("paths", "timing", "plants", "ocp", "problems", "controllers", "design",
                "scenarios", "viz")


def __getattr__(name: str):
    if name in _SUBPACKAGES:  # dm.viz.plot_loop without importing drake_mpfc.viz first
        return importlib.import_module(f"drake_mpfc.{name}")
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'drake_mpfc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
