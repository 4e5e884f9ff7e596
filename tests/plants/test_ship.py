"""The ship (4.6): model, Jacobians, output map, LeafSystem."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.integrate import solve_ivp

from drake_mpfc.plants.ship import Ship, ShipModel, ShipParameters

MODEL = ShipModel()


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
    x = rng.uniform([-1e3, -1e3, -np.pi, -0.05], [1e4, 1e3, np.pi, 0.05], size=(n, 4))
    u = rng.uniform(MODEL.input_bounds.lower, MODEL.input_bounds.upper, size=(n, 1))
    return x, u


def test_jacobians_match_finite_differences():
    x, u = random_points(200, np.random.default_rng(0))
    A, B = MODEL.jacobians(x, u)
    assert A.shape == (200, 4, 4) and B.shape == (200, 4, 1)
    assert_jacobian_close(A, central_differences(lambda xx: MODEL.f(xx, u), x))
    assert_jacobian_close(B, central_differences(lambda uu: MODEL.f(x, uu), u))


def test_output_is_the_position():
    x, _ = random_points(200, np.random.default_rng(1))
    y, C = MODEL.h(x), MODEL.output_jacobian(x)
    assert y.shape == (200, 2) and C.shape == (200, 2, 4)
    np.testing.assert_array_equal(y, x[:, :2])
    assert_jacobian_close(C, central_differences(MODEL.h, x))


def test_vectorised_equals_per_sample():
    x, u = random_points(12, np.random.default_rng(2))
    x, u = x.reshape(3, 4, 4), u.reshape(3, 4, 1)
    f, (A, B) = MODEL.f(x, u), MODEL.jacobians(x, u)
    for i in np.ndindex(3, 4):
        np.testing.assert_array_equal(f[i], MODEL.f(x[i], u[i]))
        A_i, B_i = MODEL.jacobians(x[i], u[i])
        np.testing.assert_array_equal(A[i], A_i)
        np.testing.assert_array_equal(B[i], B_i)
        np.testing.assert_array_equal(MODEL.h(x[i]), x[i][:2])


def test_right_hand_side_at_a_point():
    x, u = np.array([1.0, 2.0, 0.3, 0.01]), np.array([0.5])
    w, L, K, tau = 10.0, 3.92, -0.036, 22.32
    expected = [w * np.cos(0.3) - L * w * 0.01 * np.sin(0.3),
                w * np.sin(0.3) + L * w * 0.01 * np.cos(0.3), 0.01, (-0.01 + K * 0.5) / tau]
    np.testing.assert_allclose(MODEL.f(x, u), expected, rtol=1e-14)


def test_simulation_agrees_with_solve_ivp():
    x0, u, t_final = np.array([0.0, 10.0, 0.1, 0.0]), np.array([0.5]), 30.0
    builder = DiagramBuilder()
    plant = builder.AddSystem(Ship(x0=x0))
    source = builder.AddSystem(ConstantVectorSource(u))
    builder.Connect(source.get_output_port(), plant.get_control_input_port())
    simulator = Simulator(builder.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta5", 1.0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-12)
    simulator.AdvanceTo(t_final)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    x_drake = plant.get_state_output_port().Eval(plant_context)
    reference = solve_ivp(lambda t, x: MODEL.f(x, u), (0.0, t_final), x0,
                          method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x_drake, reference.y[:, -1], rtol=1e-6)
    np.testing.assert_array_equal(plant.get_output_port_y().Eval(plant_context), x_drake[:2])


def test_bounds_and_names():
    np.testing.assert_array_equal(MODEL.input_bounds.lower, [-0.85])
    np.testing.assert_array_equal(MODEL.input_bounds.upper, [0.85])
    assert MODEL.state_bounds.size == 4 and np.all(np.isinf(MODEL.state_bounds.upper))
    assert MODEL.state_names == ("x1", "x2", "x3", "x4") and MODEL.input_names == ("u",)


@pytest.mark.parametrize("field", ["w", "tau", "u_max"])
def test_parameters_refuse_nonpositive_values(field):
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match=field):
            ShipParameters(**{field: bad})


def test_parameters_refuse_bad_gain_and_are_frozen():
    with pytest.raises(ValueError, match="K"):
        ShipParameters(K=0.0)
    with pytest.raises(ValueError, match="L"):
        ShipParameters(L=np.inf)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ShipParameters().w = 1.0


def test_shapes_and_nan_are_refused():
    with pytest.raises(ValueError, match="4 entries"):
        MODEL.check_state([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        MODEL.check_state([0.0, 0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.f(np.zeros(4), np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        MODEL.h(np.zeros(2))
