"""The discretisation of an OCP: horizon, grid, integration, solver scaling, soft penalty.

One description shared by the OCP core (`OCP`) and every problem built on it
(`MPFCProblem`, `TrackingProblem`, `SetPointProblem`): the direct multiple-shooting
discretisation of the OCPs (2.3), (3.15), (5.6) and (5.19) on N intervals of length
h = T_p / N, inputs piecewise constant, ``substeps`` RK4 steps per interval.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_scalar


@dataclass(kw_only=True)
class Discretisation:
    """Horizon, grid and solver scaling of an OCP (keyword-only fields).

    Attributes:
        horizon: the prediction horizon T_p.
        intervals: N, the number of shooting intervals (h = T_p / N).
        substeps: RK4 steps per interval.
        state_scale, input_scale: typical magnitudes of the (augmented) states and
            inputs; the QP's variables are divided by them (badly scaled problems: torques
            of 4000 N m next to angles of 1 rad). Default: ones.
        soft_penalty: weight rho of the exact L1 penalty of the soft state bounds.
    """

    horizon: float
    intervals: int = 20
    substeps: int = 1
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    soft_penalty: float = 1e4

    def __post_init__(self):
        self.horizon = check_scalar(self.horizon, "horizon T_p", positive=True)
        for name in ("intervals", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
            setattr(self, name, int(value))
        self.soft_penalty = check_scalar(self.soft_penalty, "soft_penalty", positive=True)
        for name in ("state_scale", "input_scale"):
            s = getattr(self, name)
            if s is not None:
                s = np.asarray(s, dtype=float).reshape(-1)
                if not np.all(np.isfinite(s)) or np.any(s <= 0):
                    raise ValueError(f"{name} must be positive finite numbers, got {s}")
                setattr(self, name, s)

    @property
    def step(self) -> float:
        """h = T_p / N."""
        return self.horizon / self.intervals

    @property
    def times(self) -> np.ndarray:
        """The node times 0, h, ..., T_p."""
        return np.linspace(0.0, self.horizon, self.intervals + 1)

    def discretisation(self) -> dict:
        """The fields of this description, to pass on (``OCP(**d.discretisation())``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(Discretisation)}
