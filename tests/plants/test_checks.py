"""The check of hand-written plant models: Jacobians against central differences of f, h,
run when a problem is built (and skipped with check_model=False)."""

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.checks import check_jacobians, sample_box
from drake_mpfc.plants.cstr import CstrModel
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.plants.van_de_vusse import VanDeVusseModel
from drake_mpfc.problems import (
    MPFCProblem,
    SetPointProblem,
    TrackingProblem,
    ZeroTerminalConstraint,
)
from drake_mpfc.thesis.car import car_path
from drake_mpfc.timing import FirstOrderTimingLaw

THESIS_PLANTS = (CarModel, CstrModel, ShipModel, TwoLinkArmModel, VanDeVusseModel)


class WrongEntryCar(CarModel):
    """∂f[x2]/∂x[x3] = u1 cos(x3) written as u1 sin(x3)."""

    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        x, u = self.broadcast(x, u)
        A = A.copy()
        A[..., 1, 2] = u[..., 0] * np.sin(x[..., 2])
        return A, B


class ScaledInputCar(CarModel):
    """B scaled by 0.3."""

    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        return A, 0.3 * B


class WrongOutputCstr(CstrModel):
    """∂h/∂x off by a factor 2 (the output is the state)."""

    def output_jacobian(self, x):
        return 2.0 * super().output_jacobian(x)


class NaNCstr(CstrModel):
    """f is NaN above T = 350 K, and its Jacobians wrong there as well."""

    def f(self, x, u):
        x, u = self.broadcast(x, u)
        return np.where(x[..., 1:2] > 350.0, np.nan, super().f(x, u))

    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        x, u = self.broadcast(x, u)
        return np.where(x[..., 1:2, None] > 350.0, 7.0, A), B


@pytest.mark.parametrize("model_type", THESIS_PLANTS, ids=lambda t: t.__name__)
def test_every_thesis_plant_passes(model_type):
    model = model_type()
    for seed in range(5):
        check_jacobians(model, seed=seed)


def test_a_wrong_entry_of_A_is_refused_by_name():
    with pytest.raises(ValueError) as info:
        check_jacobians(WrongEntryCar())
    message = str(info.value)
    assert message.startswith("WrongEntryCar: ∂f[x2]/∂x[x3] = ")
    assert "at x = [" in message and "u = [" in message
    assert "finite differences give" in message and "(mismatch " in message
    assert message.endswith("fix jacobians() or pass check_model=False")


def test_input_jacobian_scaled_by_0_3_is_refused_with_the_mismatch():
    with pytest.raises(ValueError, match=r"ScaledInputCar: ∂f\[x\d\]/∂u\[u\d\]") as info:
        check_jacobians(ScaledInputCar())
    message = str(info.value)
    value = float(message.split(" = ")[1].split(" at ")[0])
    fd = float(message.split("finite differences give ")[1].split(" (")[0])
    mismatch = float(message.split("(mismatch ")[1].split(")")[0])
    assert value == pytest.approx(0.3 * fd, rel=1e-4)
    assert mismatch == pytest.approx(0.7 * abs(fd), rel=1e-3)


def test_a_wrong_output_jacobian_is_refused():
    with pytest.raises(ValueError, match=r"∂h\[\d\]/∂x\[(c_A|T)\].*fix output_jacobian\(\)"):
        check_jacobians(WrongOutputCstr())


def test_points_where_f_is_not_finite_are_skipped():
    check_jacobians(NaNCstr(), points=3)
    everywhere = NaNCstr()
    everywhere.state_bounds = Box([0.1, 360.0], [0.9, 400.0])  # f NaN at every point
    check_jacobians(everywhere)


def test_samples_lie_in_the_bounds_or_near_them():
    box = Box([0.0, -np.inf, 2.0, -np.inf], [1.0, 3.0, np.inf, np.inf])
    w = sample_box(box, 500, np.random.default_rng(1))
    assert np.all(box.violation(w) == 0.0)
    assert np.all((w[:, 1] >= 2.0) & (w[:, 2] <= 3.0) & (np.abs(w[:, 3]) <= 1.0))


def test_symbolic_models_are_exact_and_skipped(monkeypatch):
    from pydrake.symbolic import Variable

    x, u = np.array([Variable("p")]), np.array([Variable("a")])
    model = SymbolicPlantModel(x, u, [u[0] * x[0]])
    assert model.exact_derivatives and not CarModel.exact_derivatives
    monkeypatch.setattr(model, "jacobians", lambda *a: (np.zeros((1, 1)), np.zeros((1, 1))))
    check_jacobians(model)  # not evaluated


def car_problem(plant, **kw):
    return MPFCProblem(plant=plant, path=car_path(), timing=FirstOrderTimingLaw(1e-3),
                       Q=np.diag([8e4, 8e5, 8e4, 0.5]), R=np.diag([10.0, 10.0, 1.0]),
                       horizon=1.0, v_bounds=(0.0, 6.0), terminal=ZeroTerminalConstraint(),
                       **kw)


class Steady:
    """A constant reference (x_s, u_s)."""

    def __init__(self, x, u):
        self.x, self.u = np.asarray(x, float), np.asarray(u, float)

    def state(self, t):
        return np.broadcast_to(self.x, np.shape(t) + self.x.shape)

    def input(self, t):
        return np.broadcast_to(self.u, np.shape(t) + self.u.shape)


class ScaledInputCstr(CstrModel):
    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        return A, 0.3 * B


def cstr_steady(model):
    T_s, Tc_s = model.steady_state(0.6)
    return np.array([0.6, float(T_s)]), np.array([float(Tc_s)])


@pytest.mark.parametrize("build", ["mpfc", "tracking", "set_point"])
def test_problems_check_their_plant_unless_told_not_to(build):
    if build == "mpfc":
        def make(plant, **kw):
            return car_problem(plant, **kw)
        good, bad = CarModel(), ScaledInputCar()
        name = "ScaledInputCar"
    else:
        good, bad = CstrModel(), ScaledInputCstr()
        x_s, u_s = cstr_steady(good)
        name = "ScaledInputCstr"

        def make(plant, **kw):
            if build == "tracking":
                return TrackingProblem(model=plant, reference=Steady(x_s, u_s), Q=np.eye(2),
                                       R=np.eye(1), horizon=1.0, **kw)
            return SetPointProblem(plant, x_s, u_s, Q=np.eye(2), R=np.eye(1), horizon=1.0,
                                   **kw)
    assert make(good).check_model
    with pytest.raises(ValueError, match=rf"{name}: ∂f\[.*\]/∂u\[.*check_model=False"):
        make(bad)
    assert not make(bad, check_model=False).check_model
