"""The kinematic car (5.13): model, Jacobians, LeafSystem."""

import dataclasses

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.plants.car import Car, CarModel, CarParameters
from drake_mpfc.testing import (
    check_model_jacobians,
    check_vectorised,
    random_points,
    simulate_against_solve_ivp,
)

MODEL = CarModel()
STATES = Box([-30.0, -10.0, -np.pi], [0.0, 10.0, np.pi])


def test_jacobians_match_finite_differences():
    check_model_jacobians(MODEL, *random_points(MODEL, 200, 0, STATES))


def test_output_is_the_state():
    x, _ = random_points(MODEL, 5, 1, STATES)
    assert MODEL.ny == 3
    np.testing.assert_array_equal(MODEL.h(x), x)
    np.testing.assert_array_equal(MODEL.output_jacobian(x), np.broadcast_to(np.eye(3), (5, 3, 3)))


def test_vectorised_equals_per_sample():
    x, u = random_points(MODEL, 12, 2, STATES)
    check_vectorised(MODEL, x.reshape(4, 3, 3), u.reshape(4, 3, 2))


def test_simulation_agrees_with_solve_ivp_and_the_circle():
    x0, u, t_final = np.array([-30.0, 1.0, 0.3]), np.array([4.0, 0.4]), 2.0
    x_drake = simulate_against_solve_ivp(lambda builder: builder.AddSystem(Car()),
                                         MODEL, x0, u, t_final, max_step=0.1).x
    # Constant inputs drive the car on a circle of radius 1/tan(u2).
    curvature = np.tan(u[1])
    x3 = x0[2] + u[0] * curvature * t_final
    circle = [x0[0] + (np.sin(x3) - np.sin(x0[2])) / curvature,
              x0[1] - (np.cos(x3) - np.cos(x0[2])) / curvature, x3]
    np.testing.assert_allclose(x_drake, circle, rtol=1e-6)


def test_bounds_and_names():
    np.testing.assert_array_equal(MODEL.input_bounds.lower, [0.0, -0.63])
    np.testing.assert_array_equal(MODEL.input_bounds.upper, [6.0, 0.63])
    assert np.all(np.isinf(MODEL.state_bounds.lower)) and np.all(np.isinf(MODEL.state_bounds.upper))
    assert MODEL.state_names == ("x1", "x2", "x3") and MODEL.input_names == ("u1", "u2")


def test_parameters_refuse_bad_values():
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="u1_max"):
            CarParameters(u1_max=bad)
    for bad in (0.0, -0.1, np.pi / 2, 2.0, np.nan):
        with pytest.raises(ValueError, match="u2_max"):
            CarParameters(u2_max=bad)
    with pytest.raises(dataclasses.FrozenInstanceError):
        CarParameters().u1_max = 1.0
    model = CarModel(CarParameters(u1_max=3.0, u2_max=0.5))
    np.testing.assert_array_equal(model.input_bounds.upper, [3.0, 0.5])


def test_shapes_and_nan_are_refused():
    with pytest.raises(ValueError, match="3 entries"):
        MODEL.check_state([0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        MODEL.check_state([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="2 entries"):
        MODEL.check_input([1.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.f([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        Car(x0=[0.0, np.inf, 0.0])
