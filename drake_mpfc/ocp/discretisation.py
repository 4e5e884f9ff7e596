"""The discretisation of an OCP: horizon, grid, integration, solver scaling, soft penalty.

One description shared by the OCP core (`OCP`) and every problem built on it
(`MPFCProblem`, `TrackingProblem`, `SetPointProblem`): the direct multiple-shooting
discretisation of the OCPs (2.3), (3.15), (5.6) and (5.19) on N intervals of length
h = T_p / N, inputs piecewise constant, ``substeps`` RK4 steps per interval.

The solver works in scaled variables x / s_x, u / s_u. Scales left None are derived
from the bounds (`solver_scales`): s = max(|lower|, |upper|) over the finite bounds of
each variable, so that the scaled bounds are of unit size; a variable without a
nonzero finite bound gets 1, with one warning naming every such variable.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import Box, check_scalar


def solver_scales(state_scale, input_scale, state_bounds: Box, input_bounds: Box,
                  state_names: Sequence[str], input_names: Sequence[str],
                  stacklevel: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The solver's scales of the states and inputs: those given, else from the bounds.

    A scale left None is, per variable, max(|lower|, |upper|) over its finite bounds
    (`Box.magnitude`). Where that is 0 (no finite bound, or only bounds at 0 such as
    θ' >= 0) the scale is 1, and one `UserWarning` names all such variables of both
    kinds. A scale given is returned as it is (the `OCP` checks its size).
    """
    scales, missing = [], []
    for kind, scale, box, names in (("state", state_scale, state_bounds, state_names),
                                    ("input", input_scale, input_bounds, input_names)):
        if scale is not None:
            scales.append(np.asarray(scale, dtype=float).reshape(-1))
            continue
        m = box.magnitude()
        none = m <= 0.0
        names = list(names) if len(names) == m.size else [str(i) for i in range(m.size)]
        if np.any(none):
            missing.append((kind, [names[i] for i in np.flatnonzero(none)]))
        scales.append(np.where(none, 1.0, m))
    if missing:
        which = " and ".join(f"the {kind}s ({', '.join(map(repr, names))})"
                             for kind, names in missing)
        fields = " and ".join(f"{kind}_scale" for kind, _ in missing)
        warnings.warn(f"no nonzero finite bound and no scale for {which}: scale 1 used; "
                      f"give {fields} to the problem", UserWarning, stacklevel=stacklevel + 1)
    return scales[0], scales[1]


@dataclass(kw_only=True)
class Discretisation:
    """Horizon, grid and solver scaling of an OCP (keyword-only fields).

    Attributes:
        horizon: the prediction horizon T_p.
        intervals: N, the number of shooting intervals (h = T_p / N).
        substeps: RK4 steps per interval.
        state_scale, input_scale: typical magnitudes of the (augmented) states and
            inputs; the QP's variables are divided by them (badly scaled problems: torques
            of 4000 N m next to angles of 1 rad). None: a problem derives them from its
            bounds (`solver_scales`: max(|lower|, |upper|) over the finite bounds, 1 with
            a warning where there is none); an `OCP` built directly uses ones.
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

    def discretisation(self, state_bounds: Box | None = None, input_bounds: Box | None = None,
                       state_names: Sequence[str] = (),
                       input_names: Sequence[str] = ()) -> dict:
        """The fields of this description, to pass on (``OCP(**d.discretisation())``).

        With the bounds of the OCP's states and inputs (and their names), scales left
        None are derived from them (`solver_scales`).
        """
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(Discretisation)}
        if state_bounds is not None and input_bounds is not None:
            d["state_scale"], d["input_scale"] = solver_scales(
                self.state_scale, self.input_scale, state_bounds, input_bounds, state_names,
                input_names, stacklevel=3)
        return d
