"""Velocity assignment: a speed reference θ'_ref(θ) along the path.

T. Faulwasser, R. Findeisen, "Nonlinear model predictive control for constrained output
path following", IEEE TAC 61(4), 2016: besides converging to the path the output should
move along it at a prescribed speed. With an integrator-chain timing law θ' is a state,
and the MPFC cost penalises θ' - θ'_ref(θ) instead of θ (`MPFCProblem.speed_reference`).
Where the constraints make θ'_ref infeasible the optimum is slower and keeps them.

A `SpeedReference` gives θ'_ref and its first two derivatives in θ (the SQP's residual
Jacobian and its curvature): a number (constant θ'), a formula of θ differentiated exactly
by jets (`drake_mpfc.jets`), or a speed of the output along the path (`tool_speed_reference`):
θ'_ref = s / |p'(θ)|, so that |d/dt p(θ)| = s.
"""

from __future__ import annotations

import numbers

import numpy as np

from drake_mpfc.jets import Jet
from drake_mpfc.paths import Path

__all__ = ["BrakingSpeedReference", "SpeedReference", "ToolSpeedReference",
           "as_speed_reference", "braking_speed_reference", "tool_speed_reference"]


class SpeedReference:
    """θ'_ref(θ): a constant or a formula ``fn(θ)`` (using +, -, *, /, ** and the numpy
    functions of `jets.SUPPORTED_UFUNCS`, differentiated exactly)."""

    def __init__(self, value):
        if isinstance(value, numbers.Real):
            value = float(value)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"a constant speed reference must be finite and >= 0, "
                                 f"got {value}")
            self.constant, self.fn = value, None
        elif callable(value):
            self.constant, self.fn = None, value
        else:
            raise TypeError(f"speed_reference must be a number or a callable of θ, got "
                            f"{type(value).__name__}")

    def __call__(self, theta) -> np.ndarray:
        return self.derivatives(np.asarray(theta, dtype=float), 0)[0]

    def derivatives(self, theta: np.ndarray, order: int) -> np.ndarray:
        """(order + 1, n): θ'_ref and its derivatives in θ at the points ``theta`` (n,)."""
        theta = np.atleast_1d(np.asarray(theta, dtype=float))
        out = np.zeros((order + 1, theta.size))
        if self.fn is None:
            out[0] = self.constant
            return out
        value = self.fn(Jet.variable(theta, order))
        if not isinstance(value, Jet):  # a constant formula
            out[0] = np.broadcast_to(np.asarray(value, dtype=float), theta.shape)
            return out
        d = value.derivatives()
        out[:d.shape[0]] = d.reshape(d.shape[0], -1)[:order + 1]
        return out


class ToolSpeedReference(SpeedReference):
    """θ'_ref(θ) = s / |p'(θ)|: the output moves along the path at speed s (|d/dt p| = s).

    Outside the path's domain θ is clipped into it (θ'_ref constant there, its derivatives
    zero)."""

    def __init__(self, path: Path, speed: float):
        speed = float(speed)
        if not (np.isfinite(speed) and speed >= 0):
            raise ValueError(f"the tool speed must be finite and >= 0, got {speed}")
        super().__init__(0.0)
        self.path, self.speed, self.constant = path, speed, None

    def derivatives(self, theta: np.ndarray, order: int) -> np.ndarray:
        theta = np.atleast_1d(np.asarray(theta, dtype=float))
        lo, hi = self.path.domain
        inside = (theta >= lo) & (theta <= hi)
        P = self.path.derivatives(np.clip(theta, lo, hi), max(order, 2) + 1)
        d1, d2, d3 = P[1], P[2], P[3]
        n = np.linalg.norm(d1, axis=1)
        a = np.sum(d1 * d2, axis=1)  # p'·p''
        s = self.speed
        out = np.empty((order + 1, theta.size))
        out[0] = s / n
        if order >= 1:
            out[1] = np.where(inside, -s * a / n ** 3, 0.0)
        if order >= 2:
            b = np.sum(d2 * d2, axis=1) + np.sum(d1 * d3, axis=1)  # d/dθ (p'·p'')
            out[2] = np.where(inside, s * (3 * a ** 2 / n ** 5 - b / n ** 3), 0.0)
        return out


def tool_speed_reference(path: Path, speed: float) -> ToolSpeedReference:
    """θ'_ref(θ) = speed / |p'(θ)| [path units per second]: the output's speed along
    ``path`` is ``speed`` (e.g. a tool speed in m/s)."""
    return ToolSpeedReference(path, speed)


class BrakingSpeedReference(SpeedReference):
    """θ'_ref(θ) φ(θ), φ = tanh((θ_end - θ)/ℓ): a reference that comes to rest at the end
    θ_end of an open path.

    A reference that asks for speed up to the end contradicts θ <= θ_end and the end's
    terminal ingredients (θ' -> 0 there): the OCP then trades the speed term against
    infeasibility and θ overshoots. With the braking length ℓ = θ'_top²/a, a the largest
    deceleration θ'' of the timing law, the speed falls smoothly to zero and the stop never
    needs more than half of a; φ > 0.96 farther than 2ℓ from the end."""

    def __init__(self, reference: SpeedReference, end: float, length: float):
        end, length = float(end), float(length)
        if not (np.isfinite(end) and np.isfinite(length) and length > 0):
            raise ValueError(f"need a finite path end and a braking length > 0, got {end}, "
                             f"{length}")
        super().__init__(0.0)
        self.reference, self.end, self.length, self.constant = reference, end, length, None

    def derivatives(self, theta: np.ndarray, order: int) -> np.ndarray:
        r = self.reference.derivatives(theta, order)
        phi = np.tanh((self.end - np.atleast_1d(np.asarray(theta, dtype=float)))
                      / self.length)
        dphi = -(1 - phi ** 2) / self.length
        out = r * phi
        if order >= 1:
            out[1] += r[0] * dphi
        if order >= 2:
            out[2] += 2 * r[1] * dphi - 2 * r[0] * phi * (1 - phi ** 2) / self.length ** 2
        return out


def braking_speed_reference(reference, path: Path, deceleration: float, samples: int = 200
                            ) -> BrakingSpeedReference:
    """``reference`` (a `SpeedReference` or a number) brought to rest at the end of
    ``path`` with the braking length ℓ = θ'_top²/``deceleration``, θ'_top its largest value
    on the path (`BrakingSpeedReference`)."""
    reference = as_speed_reference(reference)
    deceleration = float(deceleration)
    if not (np.isfinite(deceleration) and deceleration > 0):
        raise ValueError(f"the deceleration must be positive and finite, got {deceleration}")
    top = float(np.max(reference(np.linspace(*path.domain, samples))))
    return BrakingSpeedReference(reference, path.domain[1], max(top ** 2 / deceleration,
                                                               1e-9))


def as_speed_reference(value) -> SpeedReference | None:
    """None, a `SpeedReference`, or one made from a number or a callable of θ."""
    if value is None or isinstance(value, SpeedReference):
        return value
    return SpeedReference(value)
