"""The Henson–Seborg CSTR (3.53): model, Jacobians, steady states, LeafSystem."""

import dataclasses

import numpy as np
import pytest

from drake_mpfc.plants.cstr import Cstr, CstrModel, CstrParameters
from drake_mpfc.testing import (
    check_model_jacobians,
    check_vectorised,
    random_points,
    simulate_against_solve_ivp,
)

MODEL = CstrModel()


def test_jacobians_match_finite_differences():
    check_model_jacobians(MODEL, *random_points(MODEL, 200, 0))


def test_vectorised_equals_per_sample():
    x, u = random_points(MODEL, 12, 1)
    check_vectorised(MODEL, x.reshape(3, 4, 2), u.reshape(3, 4, 1))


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
    x0, T_C = np.array([0.55, 350.0]), 305.0
    run = simulate_against_solve_ivp(lambda builder: builder.AddSystem(Cstr()), MODEL, x0,
                                     [T_C], 0.5, max_step=0.01)  # 0.5 min
    np.testing.assert_array_equal(run.y, run.x)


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
