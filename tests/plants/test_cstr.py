"""The Henson–Seborg CSTR (3.53): model, Jacobians, steady states, LeafSystem."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.integrate import solve_ivp

from drake_mpfc.plants.cstr import Cstr, CstrModel, CstrParameters

MODEL = CstrModel()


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


def samples(box, n, rng):
    return rng.uniform(box.lower, box.upper, size=(n, box.size))


def test_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    x = samples(MODEL.state_bounds, 200, rng)
    u = samples(MODEL.input_bounds, 200, rng)
    A, B = MODEL.jacobians(x, u)
    assert A.shape == (200, 2, 2) and B.shape == (200, 2, 1)
    assert_jacobian_close(A, central_differences(lambda xx: MODEL.f(xx, u), x))
    assert_jacobian_close(B, central_differences(lambda uu: MODEL.f(x, uu), u))
    C = MODEL.output_jacobian(x)
    assert_jacobian_close(C, central_differences(MODEL.h, x))


def test_vectorised_equals_per_sample():
    rng = np.random.default_rng(1)
    x = samples(MODEL.state_bounds, 12, rng).reshape(3, 4, 2)
    u = samples(MODEL.input_bounds, 12, rng).reshape(3, 4, 1)
    f = MODEL.f(x, u)
    A, B = MODEL.jacobians(x, u)
    assert f.shape == (3, 4, 2) and A.shape == (3, 4, 2, 2) and B.shape == (3, 4, 2, 1)
    for i in np.ndindex(3, 4):
        np.testing.assert_array_equal(f[i], MODEL.f(x[i], u[i]))
        A_i, B_i = MODEL.jacobians(x[i], u[i])
        np.testing.assert_array_equal(A[i], A_i)
        np.testing.assert_array_equal(B[i], B_i)
    # One input broadcast against many states.
    u_all = np.broadcast_to(u[0, 0], u.shape)
    np.testing.assert_array_equal(MODEL.f(x, u[0, 0]), MODEL.f(x, u_all))


def test_right_hand_side_at_a_point():
    # (3.53) written out with the numbers of Table 3.1.
    c_A, T, T_C = 0.5, 350.0, 300.0
    k = 7.2e10 * np.exp(-8750.0 / T) * c_A
    expected = [(1.0 - c_A) - k,
                (350.0 - T) + 5e4 / 239.0 * k + 5e4 / (100 * 239.0) * (T_C - T)]
    np.testing.assert_allclose(MODEL.f([c_A, T], [T_C]), expected, rtol=1e-14)


@pytest.mark.parametrize("c_A, T_expected, T_C_expected",
                         [(0.6, 344.4, 301.7), (0.45, 352.8, 299.2)])
def test_steady_states_of_section_3_5_5(c_A, T_expected, T_C_expected):
    T, T_C = MODEL.steady_state(c_A)
    assert T == pytest.approx(T_expected, abs=0.05)
    assert T_C == pytest.approx(T_C_expected, abs=0.05)
    np.testing.assert_allclose(MODEL.f([c_A, T], [T_C]), 0.0, atol=1e-9)


def test_steady_state_is_vectorised():
    c_A = np.linspace(0.3, 0.8, 7).reshape(7, 1)
    T, T_C = MODEL.steady_state(c_A)
    assert T.shape == T_C.shape == (7, 1)
    x = np.concatenate([c_A, T], axis=-1)
    np.testing.assert_allclose(MODEL.f(x, T_C), 0.0, atol=1e-9)
    for i in range(7):
        assert MODEL.steady_state(c_A[i, 0]) == pytest.approx((T[i, 0], T_C[i, 0]), rel=1e-15)


def test_flat_inverse_reproduces_the_dynamics():
    # c_A(t) = 0.6 - 0.01 t + 0.002 t^2: x(t), u(t) from the inversion solve (3.53).
    t = np.linspace(0.0, 2.0, 401)
    c_A = 0.6 - 0.01 * t + 0.002 * t**2
    x, u = MODEL.flat_inverse(c_A, -0.01 + 0.004 * t, 0.004)
    assert x.shape == (401, 2) and u.shape == (401, 1)
    np.testing.assert_array_equal(x[:, 0], c_A)
    dx = np.gradient(x, t, axis=0, edge_order=2)
    np.testing.assert_allclose(MODEL.f(x, u)[1:-1], dx[1:-1], rtol=1e-5, atol=1e-5)


def test_flat_inverse_refuses_unreachable_trajectories():
    with pytest.raises(ValueError, match="k"):
        MODEL.flat_inverse(0.6, 1.0)  # c_A' > q/V (c_Af - c_A)
    with pytest.raises(ValueError):
        MODEL.steady_state(-0.1)


def test_simulation_agrees_with_solve_ivp():
    x0 = np.array([0.55, 350.0])
    T_C = 305.0
    builder = DiagramBuilder()
    plant = builder.AddSystem(Cstr(x0=x0))
    source = builder.AddSystem(ConstantVectorSource([T_C]))
    builder.Connect(source.get_output_port(), plant.get_control_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, "runge_kutta5", 0.01)
    simulator.get_mutable_integrator().set_target_accuracy(1e-12)
    t_final = 0.5  # min
    simulator.AdvanceTo(t_final)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    x_drake = plant.get_state_output_port().Eval(plant_context)
    y_drake = plant.get_output_port_y().Eval(plant_context)
    reference = solve_ivp(lambda t, x: MODEL.f(x, [T_C]), (0.0, t_final), x0,
                          method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x_drake, reference.y[:, -1], rtol=1e-6)
    np.testing.assert_array_equal(y_drake, x_drake)


def test_default_initial_state_is_the_first_set_point():
    plant = Cstr()
    x = plant.get_state_output_port().Eval(plant.CreateDefaultContext())
    np.testing.assert_allclose(x, [0.6, MODEL.steady_state(0.6)[0]])


def test_bounds_and_names():
    np.testing.assert_array_equal(MODEL.state_bounds.lower, [0.1, 300.0])
    np.testing.assert_array_equal(MODEL.state_bounds.upper, [0.9, 400.0])
    np.testing.assert_array_equal(MODEL.input_bounds.lower, [270.0])
    np.testing.assert_array_equal(MODEL.input_bounds.upper, [350.0])
    assert MODEL.state_names == ("c_A", "T") and MODEL.input_names == ("T_C",)


@pytest.mark.parametrize("field", ["q", "V", "c_f", "T_f", "rho", "C_p", "E_over_R", "k0", "UA"])
def test_parameters_refuse_nonpositive_values(field):
    with pytest.raises(ValueError, match=field):
        CstrParameters(**{field: 0.0})
    with pytest.raises(ValueError, match=field):
        CstrParameters(**{field: -1.0})


def test_parameters_refuse_nan_and_are_frozen():
    with pytest.raises(ValueError, match="Delta_H"):
        CstrParameters(Delta_H=np.nan)
    with pytest.raises(dataclasses.FrozenInstanceError):
        CstrParameters().q = 1.0
    with pytest.raises(TypeError):
        CstrModel(params={"q": 100.0})


def test_shapes_and_nan_are_refused():
    with pytest.raises(ValueError, match="2 entries"):
        MODEL.check_state([0.5, 350.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        MODEL.check_state([np.nan, 350.0])
    with pytest.raises(ValueError, match="1 entries"):
        MODEL.check_input([300.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.f([0.5, 350.0, 1.0], [300.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.jacobians([0.5, 350.0], 300.0)
    with pytest.raises(ValueError):
        Cstr(x0=[0.5])
