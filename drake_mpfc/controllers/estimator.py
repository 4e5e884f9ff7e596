"""State and input-disturbance estimation for offset-free MPFC: a discrete extended
Kalman filter as a Drake system.

The filter estimates ξ = (x, d) of the disturbance model (`AugmentedDisturbanceModel`)

    x' = f(x, w(u, d)),   d' = 0 (+ a random walk),   y = x + v,
    w = u + d (an input offset) or u ∘ (1 + d) (an input gain),

from the measured state y and the input u the controller applied, at the instants
t_j = j Δ (Δ: the hold's interval, on which u is constant). With Φ the RK4 map of the
augmented model over Δ (the OCP's integrator and substeps) and F = ∂Φ/∂ξ:

    prediction   ξ⁻ = Φ(ξ_{j-1}, u_{j-1}),     P⁻ = F P_{j-1} Fᵀ + W
    correction   S = C P⁻ Cᵀ + V,  K = P⁻ Cᵀ S⁻¹,  ξ_j = ξ⁻ + K (y_j - C ξ⁻),
                 P_j = (I - K C) P⁻ (I - K C)ᵀ + K V Kᵀ    (Joseph form)

with C = [I 0], W = diag(σ_x², σ_d²) per step and V = diag(σ_v²). A constant d makes
the MPFC's prediction x' = f(x, w(u, d̂)) agree with the plant in steady state: the
predictive controller then removes the offset a constant mismatch leaves (Pannocchia &
Rawlings 2003). Observability of (x, d) with y = x needs ∂f/∂u of full column rank (and, for a
gain, u ≠ 0 entrywise).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_mpfc.bounds import check_vector
from drake_mpfc.ocp.shooting import rk4_with_sensitivities
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.plants.disturbance import AugmentedDisturbanceModel


class DisturbanceEstimator(LeafSystem):
    """The extended Kalman filter of (x, d) (see the module), discrete every ``period``.

    @system
    name: DisturbanceEstimator
    input_ports:
    - measurement
    - control
    output_ports:
    - estimated_state
    - estimated_disturbance
    @endsystem

    ``measurement`` is the measured state y (nx), ``control`` the input u the controller
    holds (nu), constant on the pieces [t_{j-1}, t_j). The outputs are the estimate at
    the current instant t_j: the correction with y(t_j) of the prediction from the
    stored estimate at t_{j-1} under the u held over [t_{j-1}, t_j) (read before the
    instant's updates latch the next input), so a controller sampling at t_j reads the
    estimate of t_j, not that of t_{j-1}. Before the first instant (at t_0) the outputs
    are (y(t_0), d0). The periodic update at t_j stores what the outputs give.

    Args:
        model: the nominal plant model (the controller's).
        period: Δ, the interval on which the input is constant.
        measurement_std: σ_v per state (nx).
        process_std: σ_x per state and step (nx).
        disturbance_std: σ_d per input and step (nu): how fast d̂ may move.
        substeps: RK4 steps per Δ.
        gain: d is an input gain, w = u ∘ (1 + d), instead of an offset w = u + d.
        d0, disturbance_std0: the disturbance's initial estimate and standard deviation
            (default zeros and 10 disturbance_std).
    """

    def __init__(self, model: PlantModel, period: float, measurement_std, process_std,
                 disturbance_std, substeps: int = 1, d0=None, disturbance_std0=None,
                 gain: bool = False):
        super().__init__()
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be positive, got {period}")
        self.model = model
        self.augmented = AugmentedDisturbanceModel(model, gain)
        n, m = model.nx, model.nu
        self.nx, self.nu, self.period, self.substeps = n, m, float(period), int(substeps)
        sv = check_vector(measurement_std, n, "measurement_std")
        sx = check_vector(process_std, n, "process_std")
        sd = check_vector(disturbance_std, m, "disturbance_std")
        for name, s in (("measurement_std", sv), ("process_std", sx),
                        ("disturbance_std", sd)):
            if np.any(s < 0):
                raise ValueError(f"{name} must be >= 0, got {s.tolist()}")
        if np.any(sv <= 0):
            raise ValueError(f"measurement_std must be > 0, got {sv.tolist()}")
        self.V = np.diag(sv ** 2)
        self.W = np.diag(np.r_[sx, sd] ** 2)
        self.d0 = np.zeros(m) if d0 is None else check_vector(d0, m, "d0")
        s0 = 10 * sd if disturbance_std0 is None else check_vector(disturbance_std0, m,
                                                                  "disturbance_std0")
        self.P0 = np.diag(np.r_[sv, s0] ** 2)
        self.C = np.eye(n + m)[:n]
        k = n + m
        # [started, ξ (n + m), P ((n + m)²)]
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(1 + k + k * k)))
        self._y = self.DeclareVectorInputPort("measurement", n)
        self._u = self.DeclareVectorInputPort("control", m)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialise)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.period, self._update)
        deps = {self.discrete_state_ticket(self._state), self._y.ticket(), self._u.ticket()}
        self._x_hat = self.DeclareVectorOutputPort(
            "estimated_state", n, lambda c, o: o.SetFromVector(self._estimate(c)[0][:n]), deps)
        self._d_hat = self.DeclareVectorOutputPort(
            "estimated_disturbance", m,
            lambda c, o: o.SetFromVector(self._estimate(c)[0][n:]), deps)

    # ports
    def get_measurement_input_port(self):
        return self._y

    def get_control_input_port(self):
        return self._u

    def get_estimated_state_output_port(self):
        return self._x_hat

    def get_estimated_disturbance_output_port(self):
        return self._d_hat

    # the filter
    def step(self, xi, P, u, y):
        """One prediction over Δ under u and the correction with y: (ξ_j, P_j)."""
        Phi, F, _ = rk4_with_sensitivities(self.augmented, xi[None, :], u[None, :],
                                           self.period, self.substeps)
        xi_p, F = Phi[0], F[0]
        P_p = F @ P @ F.T + self.W
        return self.correct(xi_p, P_p, y)

    def correct(self, xi, P, y):
        """The correction of a prediction (ξ⁻, P⁻) with the measurement y."""
        C = self.C
        S = C @ P @ C.T + self.V
        K = np.linalg.solve(S, C @ P).T
        IKC = np.eye(P.shape[0]) - K @ C
        return xi + K @ (y - C @ xi), IKC @ P @ IKC.T + K @ self.V @ K.T

    def stored(self, context):
        """(started, ξ, P) in the context: the estimate of the last instant."""
        s = context.get_discrete_state(self._state).get_value()
        k = self.nx + self.nu
        return bool(s[0]), s[1:1 + k], s[1 + k:].reshape(k, k)

    def _estimate(self, context):
        started, xi, P = self.stored(context)
        y = self._y.Eval(context)
        if not started:
            return np.r_[y, self.d0], self.P0
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(xi))):
            return np.r_[y, xi[self.nx:]], P  # a NaN measurement: nothing to learn from
        return self.step(xi, P, self._u.Eval(context), y)

    def _store(self, state, xi, P):
        state.get_mutable_vector(self._state).SetFromVector(np.r_[1.0, xi, P.ravel()])

    def _initialise(self, context, state):
        self._store(state, np.r_[self._y.Eval(context), self.d0], self.P0)

    def _update(self, context, state):
        self._store(state, *self._estimate(context))
