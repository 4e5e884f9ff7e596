"""Sampled-data predictive controllers as Drake systems: MPFC, tracking and set-point NMPC;
the disturbance estimator of offset-free MPFC."""

from .base import Decision, SampledDataController, shift_prediction, usable
from .decision_log import DecisionLogger
from .estimator import DisturbanceEstimator
from .loop_log import LogLoop, LoopLog
from .mpfc import MPFC
from .setpoint import SetPointNMPC
from .status import SolverStatus
from .tracking import TrackingNMPC, TwoDofController, TwoDofLaw

__all__ = [
    "MPFC", "Decision", "DecisionLogger", "DisturbanceEstimator", "LogLoop", "LoopLog",
    "SampledDataController",
    "SetPointNMPC", "SolverStatus", "TrackingNMPC", "TwoDofController", "TwoDofLaw",
    "shift_prediction", "usable",
]
