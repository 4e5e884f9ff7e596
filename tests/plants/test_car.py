"""The kinematic car (5.13): model, Jacobians, LeafSystem."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.integrate import solve_ivp

from drake_mpfc.plants.car import Car, CarModel, CarParameters

MODEL = CarModel()


def central_differences(fun, w, rel=1e-6):
    """∂fun/∂w by central differences along the last axis of w (vectorised fun)."""
    w = np.asarray(w, dtype=float)
    step = rel * np.maximum(1.0, np.abs(w))
    columns = []
    for j in range(w.shape[-1]):
        dw = np.zeros_like(w)
        dw[..., j] = step[..., j]
        columns.append((fun(w + dw) - fun(w - dw)) / (2.0 * step[..., j, None]))
    return np.stack(columns, axis=-1)


def assert_jacobian_close(J, J_fd, rtol=1e-6):
    scale = np.max(np.abs(J), axis=(-2, -1), keepdims=True)
    assert np.all(np.abs(J - J_fd) <= rtol * (np.abs(J) + scale)), np.max(np.abs(J - J_fd))


def random_points(n, rng):
    x = rng.uniform([-30.0, -10.0, -np.pi], [0.0, 10.0, np.pi], size=(n, 3))
    u = rng.uniform(MODEL.input_bounds.lower, MODEL.input_bounds.upper, size=(n, 2))
    return x, u


def test_jacobians_match_finite_differences():
    x, u = random_points(200, np.random.default_rng(0))
    A, B = MODEL.jacobians(x, u)
    assert A.shape == (200, 3, 3) and B.shape == (200, 3, 2)
    assert_jacobian_close(A, central_differences(lambda xx: MODEL.f(xx, u), x))
    assert_jacobian_close(B, central_differences(lambda uu: MODEL.f(x, uu), u))
    assert_jacobian_close(MODEL.output_jacobian(x), central_differences(MODEL.h, x))


def test_output_is_the_state():
    x, _ = random_points(5, np.random.default_rng(1))
    assert MODEL.ny == 3
    np.testing.assert_array_equal(MODEL.h(x), x)
    np.testing.assert_array_equal(MODEL.output_jacobian(x), np.broadcast_to(np.eye(3), (5, 3, 3)))


def test_vectorised_equals_per_sample():
    x, u = random_points(12, np.random.default_rng(2))
    x, u = x.reshape(4, 3, 3), u.reshape(4, 3, 2)
    f, (A, B) = MODEL.f(x, u), MODEL.jacobians(x, u)
    for i in np.ndindex(4, 3):
        np.testing.assert_array_equal(f[i], MODEL.f(x[i], u[i]))
        A_i, B_i = MODEL.jacobians(x[i], u[i])
        np.testing.assert_array_equal(A[i], A_i)
        np.testing.assert_array_equal(B[i], B_i)


def simulate(x0, u, t_final):
    builder = DiagramBuilder()
    plant = builder.AddSystem(Car(x0=x0))
    source = builder.AddSystem(ConstantVectorSource(u))
    builder.Connect(source.get_output_port(), plant.get_control_input_port())
    simulator = Simulator(builder.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta5", 0.1)
    simulator.get_mutable_integrator().set_target_accuracy(1e-12)
    simulator.AdvanceTo(t_final)
    return plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(simulator.get_context()))


def test_simulation_agrees_with_solve_ivp_and_the_circle():
    x0, u, t_final = np.array([-30.0, 1.0, 0.3]), np.array([4.0, 0.4]), 2.0
    x_drake = simulate(x0, u, t_final)
    reference = solve_ivp(lambda t, x: MODEL.f(x, u), (0.0, t_final), x0,
                          method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x_drake, reference.y[:, -1], rtol=1e-6)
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
