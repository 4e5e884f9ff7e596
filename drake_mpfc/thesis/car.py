"""The kinematic car of Example 4.3 and Section 5.1.4: path (5.14), systems, penalties.

- `car_path` is (5.14).
- `car_system` is (5.13) with y = (x1, x2) as a `SymbolicSystem` (no vector relative
  degree), `CarFlat` the same car as a flat system (Example 4.3); `car_symbolic_model`
  is `CarModel` (output y = x) written symbolically, a `SymbolicPlantModel`.
- `car_path_following_inputs` are the exact path-following inputs along P,
  `car_input_offset` the offset ũ of Section 5.1.4, `CAR_Q_HAT`, `CAR_R` its weights,
  `CAR_LAMBDA` the timing law's λ and `CAR_E1`, `CAR_E2` its end penalties;
  `car_stage_cost` and `car_example_profile` the check of (5.12a), `car_fig_5_3_data` and
  `car_fig_5_4_data` the data of Figs. 5.3 and 5.4.
"""

from __future__ import annotations

import numpy as np

from drake_mpfc.design.flat_systems import FlatSystem
from drake_mpfc.design.penalties import (
    PathFollowingProfile,
    PathFollowingTrajectory,
    PowerEndPenalty,
    path_following_profile,
    path_following_stage_cost,
    path_following_trajectory,
)
from drake_mpfc.design.symbolic_systems import SymbolicSystem, plant_variables
from drake_mpfc.jets import derivative
from drake_mpfc.paths import FunctionPath, Path
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.symbolic import ignore_fp_errors
from drake_mpfc.timing import FirstOrderTimingLaw

__all__ = [
    "car_path", "car_system", "car_symbolic_model", "CarFlat", "car_path_following_inputs",
    "car_input_offset", "CAR_Q_HAT", "CAR_R", "CAR_LAMBDA", "CAR_E1", "CAR_E2", "car_stage_cost",
    "car_example_profile", "car_fig_5_3_data", "car_fig_5_4_data",
]


def car_path(alpha=6.0, beta=5.0, gamma=20.0, omega=0.35, theta0=-30.0) -> FunctionPath:
    """(5.14): p(θ) = (θ, ρ(θ), arctan ρ'(θ)), ρ(θ) = -α log(γ/(β+|θ|)) sin(ωθ), θ ∈ [θ0, 0].

    On θ ≤ 0, |θ| = -θ, so ρ is written with β - θ: smooth up to the end θ = 0 (left-sided),
    and -log(γ/(β - θ)) as log(β - θ) - log γ: the log of a linear function has a closed-form
    series in `drake_mpfc.jets`, cheaper than the general recurrence.
    """
    if not theta0 < 0:
        raise ValueError(f"theta0 must be < 0, got {theta0}")
    log_gamma = np.log(gamma)

    def rho(th):
        return alpha * (np.log(beta - th) - log_gamma) * np.sin(omega * th)

    def fn(th):
        r = rho(th)
        return th, r, np.arctan(derivative(r))

    return FunctionPath(fn, (theta0, 0.0), dim=3, name="car (5.14)")


@ignore_fp_errors
def car_system(model: CarModel | None = None) -> SymbolicSystem:
    """The kinematic car (5.13) with the flat output y = (x1, x2) of Example 4.3.

    Its decoupling matrix [[cos x3, 0], [sin x3, 0]] is singular everywhere: the car is flat
    but has no vector relative degree for this output.
    """
    model = CarModel() if model is None else model
    x, u = plant_variables(model)
    f = [u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[0] * np.tan(u[1])]
    return SymbolicSystem(f, x[:2], x, u, name="car (5.13)")


def car_symbolic_model(model: CarModel | None = None) -> SymbolicPlantModel:
    """`CarModel` from the expressions of `car_system`: (5.13) with the state as output
    (the path (5.14) lives in the state space), the model's bounds and names."""
    model = CarModel() if model is None else model
    system = car_system(model)
    return system.plant_model(model, h=system.x)


class CarFlat(FlatSystem):
    """The kinematic car (4.61) with the flat output y = (x1, x2) (Example 4.3).

    Φ = (y1, y2, arctan(y2'/y1')), Ψ1 = y1' sqrt(1 + (y2'/y1')²),
    Ψ2 = arctan((1 + (y2'/y1')²)^(-3/2) (y2'' y1' - y2' y1'')/y1'³), valid for a yaw in
    (-π/2, π/2), i.e. y1' > 0. Along a path the yaw is arctan(p2'/p1') and the steering angle
    depends on the geometry only, so the maps are continuous at rest (the thesis's
    substitution for p = (θ, ρ(θ))); the flat output's domain is then p1'(θ) > 0.
    """

    orders = (2, 2)
    validity_names = ("yaw in (-π/2, π/2)",)
    name = "kinematic car (4.61)"

    def __init__(self, model: CarModel | None = None):
        self.model = CarModel() if model is None else model

    def output(self, x):
        return np.asarray(x, dtype=float)[..., :2]

    def state(self, Y, w):
        return (Y[0][0], Y[1][0], np.arctan(Y[1][1] / Y[0][1]))

    def input(self, Y, w):
        y1d, y1dd, y2d, y2dd = Y[0][1], Y[0][2], Y[1][1], Y[1][2]
        s2 = y1d * y1d + y2d * y2d
        return (np.sqrt(s2), np.arctan((y1d * y2dd - y2d * y1dd) / s2**1.5))

    def validity(self, Y, w):
        return {"yaw in (-π/2, π/2)": Y[0][1]}

    def state_on_path(self, P, Z, Y, w):
        return (P[0][0], P[1][0], np.arctan(P[1][1] / P[0][1]))

    def input_on_path(self, P, Z, Y, w):
        p1d, p1dd, p2d, p2dd = P[0][1], P[0][2], P[1][1], P[1][2]
        s2 = p1d * p1d + p2d * p2d
        return (Z[1] * np.sqrt(s2), np.arctan((p1d * p2dd - p2d * p1dd) / s2**1.5))

    def validity_on_path(self, P, Z, Y, w):
        p1d, p2d = P[0][1], P[1][1]
        return {"yaw in (-π/2, π/2)": p1d / np.sqrt(p1d * p1d + p2d * p2d)}  # cos x3


def car_path_following_inputs(path: Path, theta, theta_dot) -> np.ndarray:
    """Exact path-following inputs of the car (4.61) along the planar part (p1, p2) of P.

    u1 = θ' |(p1', p2')|, u2 = arctan κ, κ = (p1' p2'' - p2' p1'') / |(p1', p2')|^3, heading
    x3 = atan2(p2', p1'). For p = (θ, ρ(θ), ...) this is Example 4.3:
    u1 = θ' sqrt(1 + ρ'^2), u2 = arctan((1 + ρ'^2)^(-3/2) ρ''). Returns (..., 2) = (u1, u2).
    """
    if path.dim < 2:
        raise ValueError(f"the car needs a planar path, got dimension {path.dim}")
    d = path.derivatives(theta, 2)  # refuses θ outside the domain
    d1, d2 = d[1][..., :2], d[2][..., :2]
    speed = np.hypot(d1[..., 0], d1[..., 1])
    kappa = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / speed**3
    theta_dot = np.asarray(theta_dot, dtype=float)
    if not np.all(np.isfinite(theta_dot)):
        raise ValueError("theta_dot must be finite")
    u1 = theta_dot * speed
    return np.stack(np.broadcast_arrays(u1, np.arctan(kappa)), axis=-1)


def car_input_offset(path: Path | None = None) -> np.ndarray:
    """ũ = (0, u2_P(0)) of Section 5.1.4: the steering that holds the end of P, ≈ (0, -0.0288)."""
    path = car_path() if path is None else path
    return np.array([0.0, car_path_following_inputs(path, path.domain[1], 0.0)[1]])


CAR_Q_HAT = 8.0 * np.diag([1e4, 1e5, 1e4, 1.0 / 16.0])
"""Q^ of Section 5.1.4 on (x - p(θ), θ): q^ = 8/16 = 0.5 on θ."""
CAR_R = np.diag([10.0, 10.0, 1.0])
"""R of Section 5.1.4 on (u - ũ, v)."""
CAR_Q_HAT.setflags(write=False)
CAR_R.setflags(write=False)
CAR_LAMBDA = 1e-3
"""λ of the timing law θ' = -λθ + v (+1e-3, not the -1e-3 printed in 5.1.4:
docs/thesis_examples.md, erratum ER6)."""
CAR_E1 = PowerEndPenalty(1900.0, 1)
"""E1(θ) = -1900 θ of Section 5.1.4 ((5.12b) with η = 1900, k = 1)."""
CAR_E2 = PowerEndPenalty(450.0, 2)
"""E2(θ) = (450/2) θ² = 225 θ² of Section 5.1.4 ((5.12b) with η = 450, k = 2)."""


def car_stage_cost(path: Path | None = None, Q_hat=CAR_Q_HAT, R=CAR_R):
    """F of (5.11) for the car with ũ from `car_input_offset` (Section 5.1.4)."""
    path = car_path() if path is None else path
    return path_following_stage_cost(path, Q_hat, R, car_input_offset(path),
                                     car_path_following_inputs)


def car_example_profile(v=0.0, theta_grid=None, Q_hat=CAR_Q_HAT, R=CAR_R,
                        lam: float = CAR_LAMBDA) -> PathFollowingProfile:
    """Exact path following of the car along (5.14) with θ' = -λθ + v.

    λ = +1e-3, not the -1e-3 printed in 5.1.4 (docs/thesis_examples.md, ER6: Assumption 5.2 and
    Fig. 5.3 need θ' = -λθ > 0 for v = 0).
    """
    path = car_path()
    return path_following_profile(path, FirstOrderTimingLaw(lam), car_stage_cost(path, Q_hat, R),
                                  v, theta_grid)


def car_fig_5_3_data(times, v=0.0, lam: float = CAR_LAMBDA) -> PathFollowingTrajectory:
    """Fig. 5.3: u1_P(t), u2_P(t) along (5.14) for v = 0, θ(t) = θ0 e^(-λt), θ0 = -30."""
    return path_following_trajectory(car_path(), FirstOrderTimingLaw(lam), times, v,
                                     path_inputs=car_path_following_inputs)


def car_fig_5_4_data(penalties=None, theta_grid=None, Q_hat=CAR_Q_HAT, R=CAR_R,
                     lam: float = CAR_LAMBDA):
    """Fig. 5.4: (θ, F along P, dE/dθ·g(θ, 0) for each penalty, shape (len, M)).

    Default penalties: the thesis's `CAR_E1` = -1900 θ (η = 1900, k = 1) and
    `CAR_E2` = (450/2) θ² (η = 450, k = 2).
    """
    if penalties is None:
        penalties = (CAR_E1, CAR_E2)
    prof = car_example_profile(0.0, theta_grid, Q_hat, R, lam)
    return prof.theta, prof.stage_cost, np.array([prof.penalty_rate(p) for p in penalties])
