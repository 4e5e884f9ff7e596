"""A plant model with a constant input disturbance: x' = f(x, w(u, d)), y = h(x).

Offset-free MPC (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009) predicts
with a disturbance model whose constant disturbance an estimator tracks: here the
disturbance d enters where the input does, d' = 0,

    x' = f(x, w),   w = u + d (an input offset)  or  w = u ∘ (1 + d) (an input gain),
    d' = 0,   y = h(x).

An offset is constant under a constant additive mismatch (a torque bias, a payload's
gravity torque at rest); a gain is constant under a mismatch of the input's gain (the
ship's rudder gain K), where the equivalent offset d = (K/K_nom - 1) u changes with every
rudder move and a constant one mispredicts each turn.

`InputDisturbanceModel` is the prediction model of an OCP with a given d (the
``disturbance``, set before each solve by the controller that reads the estimate);
`AugmentedDisturbanceModel` is the model of (x, d) with input u, the estimator's.
With the full state measured, (x, d) is observable wherever ∂f/∂u has full column rank
(a change of d then changes x'; for a gain, also u ≠ 0 entrywise), as for the ship (4.6)
and the arm (5.21) (∂f/∂u = (0, B(q)^-1)). A mismatch of another kind (a payload's
inertia) shows as the d that explains the measured x' at the current state and input,
constant where the motion is (at rest at the path's end).
"""

from __future__ import annotations

import numpy as np

from drake_mpfc.bounds import Box

from .base import PlantModel


def _check_model(model):
    if not isinstance(model, PlantModel):
        raise TypeError(f"model must be a PlantModel, got {type(model).__name__}")


class InputDisturbanceModel(PlantModel):
    """``model`` with u replaced by w = u + d (``gain`` False) or u ∘ (1 + d) (True):
    f(x, w) and its Jacobians, the same h and bounds.

    ``disturbance`` (nu,) is d, zeros at construction. The bounds are those of u, the
    input the controller applies (the plant receives u, the model's d explains what the
    plant does with it).
    """

    def __init__(self, model: PlantModel, gain: bool = False):
        _check_model(model)
        self.model, self.gain = model, bool(gain)
        self.nx, self.nu, self.ny = model.nx, model.nu, model.ny
        self.state_names, self.input_names = model.state_names, model.input_names
        self.state_bounds, self.input_bounds = model.state_bounds, model.input_bounds
        self.exact_derivatives = model.exact_derivatives
        self.batched_stages = model.batched_stages  # (its linearize is the model's)
        self.params = getattr(model, "params", None)
        self._d = np.zeros(model.nu)

    @property
    def disturbance(self) -> np.ndarray:
        return self._d

    @disturbance.setter
    def disturbance(self, d):
        self._d = self.model.check_input(d, "disturbance")

    def input_for(self, w) -> np.ndarray:
        """The u the model turns into w: w - d for an offset, w / (1 + d) for a gain (the
        steady input of an OCP whose nominal steady input is w)."""
        w = np.asarray(w, dtype=float)
        return w / (1.0 + self._d) if self.gain else w - self._d

    def _w(self, x, u):
        x, u = self.broadcast(x, u)
        return x, (u * (1.0 + self._d) if self.gain else u + self._d)

    def _du(self):
        """∂w/∂u (diagonal)."""
        return 1.0 + self._d if self.gain else np.ones(self.nu)

    def f(self, x, u):
        return self.model.f(*self._w(x, u))

    def jacobians(self, x, u):
        return self.linearize(x, u)[1:]

    def linearize(self, x, u):
        f, A, B = self.model.linearize(*self._w(x, u))
        return f, A, B * self._du()

    def h(self, x):
        return self.model.h(x)

    def output_jacobian(self, x):
        return self.model.output_jacobian(x)

    def constant_output_jacobian(self):
        return self.model.constant_output_jacobian()

    def output_rate(self, x, u):
        y_dot, y_x, y_u = self.model.output_rate(*self._w(x, u))
        return y_dot, y_x, y_u * self._du()

    def output_hessians(self, x):
        return self.model.output_hessians(x)

    def output_curvature(self, x, lam):
        return self.model.output_curvature(x, lam)

    def output_rate_curvature(self, x, u, mu):
        H = self.model.output_rate_curvature(*self._w(x, u), mu)
        T = np.r_[np.ones(self.nx), self._du()]
        return H * T[:, None] * T[None, :]


class AugmentedDisturbanceModel(PlantModel):
    """The model of ξ = (x, d) with input u: x' = f(x, w(u, d)), d' = 0, with the Jacobians

        A_ξ = [[∂f/∂x, ∂f/∂w ∂w/∂d], [0, 0]],   B_ξ = [[∂f/∂w ∂w/∂u], [0]],

    ∂w/∂d = I, ∂w/∂u = I for an offset, diag(u) and diag(1 + d) for a gain
    (`InputDisturbanceModel`); y = the first nx entries of ξ (the measured state)."""

    def __init__(self, model: PlantModel, gain: bool = False):
        _check_model(model)
        self.model, self.gain = model, bool(gain)
        n, m = model.nx, model.nu
        self.nx, self.nu, self.ny = n + m, m, n
        self.state_names = tuple(model.state_names) + tuple(f"d_{s}" for s in model.input_names)
        self.input_names = model.input_names
        inf = np.full(m, np.inf)
        self.state_bounds = Box(np.r_[model.state_bounds.lower, -inf],
                                np.r_[model.state_bounds.upper, inf])
        self.input_bounds = model.input_bounds

    def linearize(self, xa, u):
        xa, u = self.broadcast(xa, u)
        n, m = self.model.nx, self.model.nu
        d = xa[..., n:]
        w = u * (1.0 + d) if self.gain else u + d
        f, A, B = self.model.linearize(xa[..., :n], w)
        lead = f.shape[:-1]
        fa = np.concatenate([f, np.zeros(lead + (m,))], axis=-1)
        Aa = np.zeros(lead + (n + m, n + m))
        Aa[..., :n, :n] = A
        Aa[..., :n, n:] = B * u[..., None, :] if self.gain else B
        Ba = np.zeros(lead + (n + m, m))
        Ba[..., :n, :] = B * (1.0 + d[..., None, :]) if self.gain else B
        return fa, Aa, Ba

    def f(self, xa, u):
        return self.linearize(xa, u)[0]

    def jacobians(self, xa, u):
        return self.linearize(xa, u)[1:]

    def h(self, xa):
        return np.asarray(xa, dtype=float)[..., :self.model.nx]

    def output_jacobian(self, xa):
        xa = np.asarray(xa, dtype=float)
        C = np.eye(self.nx)[:self.model.nx]
        return np.broadcast_to(C, xa.shape[:-1] + C.shape).copy()
