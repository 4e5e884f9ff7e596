"""The Van de Vusse CSTR (4.62) with flat output (4.63): model, Jacobians, steady states."""

import dataclasses

import numpy as np
import pytest

from drake_mpfc.plants.van_de_vusse import VanDeVusse, VanDeVusseModel, VanDeVusseParameters
from drake_mpfc.testing import (
    check_model_jacobians,
    check_vectorised,
    random_points,
    simulate_against_solve_ivp,
)

MODEL = VanDeVusseModel()
C_IN = MODEL.params.c_in
# States and inputs inside the bounds (c_B, T and u1 are bounded only physically).
STATES = ([2.0, 0.3, 90.0], [10.0, 3.0, 130.0])
INPUTS = ([0.0, 106.2], [40.0, 115.0])


def p2(T):
    """P2 of Section 4.4.2: the flat output's second component along T."""
    return 2.0 * np.sqrt((MODEL.k1(T) + C_IN * MODEL.k2(T)) / MODEL.k1(T))


def test_jacobians_match_finite_differences():
    check_model_jacobians(MODEL, *random_points(MODEL, 200, 0, STATES, INPUTS))


def test_flat_output():
    x, _ = random_points(MODEL, 200, 1, STATES, INPUTS)
    y = MODEL.h(x)
    np.testing.assert_array_equal(y[:, 0], x[:, 2])
    np.testing.assert_allclose(y[:, 1], (C_IN - x[:, 0]) / x[:, 1], rtol=1e-15)


def test_vectorised_equals_per_sample():
    x, u = random_points(MODEL, 10, 2, STATES, INPUTS)
    check_vectorised(MODEL, x.reshape(2, 5, 3), u.reshape(2, 5, 2))


def test_rate_constants():
    p = MODEL.params
    T = np.array([100.0, 110.0, 120.0])
    np.testing.assert_allclose(MODEL.k1(T), 1.287e12 * np.exp(-9758.3 / (T + 273.15)))
    np.testing.assert_allclose(MODEL.k2(T), 9.043e9 * np.exp(-8560.0 / (T + 273.15)))
    assert (p.E1, p.H_AD, p.c_in, p.k20, p.delta) == (9758.3, -41.85, 5.1, 9.043e9, 0.3522)


def test_corrected_e1_joins_the_two_paths():
    # Erratum of Table 4.1: with E1 = 9758.3, P2(110 °C) meets the end 2.69 of P1.
    assert p2(110.0) == pytest.approx(2.696, abs=1e-3)
    misprinted = VanDeVusseModel(VanDeVusseParameters(E1=9578.3))
    k1, k2 = misprinted.k1(110.0), misprinted.k2(110.0)
    assert 2.0 * np.sqrt((k1 + C_IN * k2) / k1) == pytest.approx(2.459, abs=1e-3)


def test_steady_states_along_p2_are_consistent():
    T = np.linspace(110.0, 114.21, 25)
    y = np.stack([T, p2(T)], axis=-1)
    x, u = MODEL.steady_state(y)
    assert x.shape == (25, 3) and u.shape == (25, 2)
    np.testing.assert_allclose(MODEL.h(x), y, rtol=1e-13)
    np.testing.assert_allclose(MODEL.f(x, u), 0.0, atol=1e-9)
    # Steady-state consistency (Definition 4.4): inside the state and input constraints.
    assert np.all(MODEL.state_bounds.violation(x) == 0.0)
    assert np.all(MODEL.input_bounds.violation(u) == 0.0)
    for i in (0, 12, 24):
        x_i, u_i = MODEL.steady_state(y[i])
        np.testing.assert_array_equal(x_i, x[i])
        np.testing.assert_array_equal(u_i, u[i])


def test_steady_states_along_p1_are_consistent():
    y = np.stack([np.full(10, 110.0), np.linspace(2.2, 2.69, 10)], axis=-1)
    x, u = MODEL.steady_state(y)
    np.testing.assert_allclose(MODEL.h(x), y, rtol=1e-13)
    np.testing.assert_allclose(MODEL.f(x, u), 0.0, atol=1e-9)
    assert np.all(MODEL.state_bounds.violation(x) == 0.0)
    assert np.all(MODEL.input_bounds.violation(u) == 0.0)


def test_steady_state_refuses_unreachable_outputs():
    y2_min = 2.0 * np.sqrt(C_IN * MODEL.k2(110.0) / MODEL.k1(110.0))
    with pytest.raises(ValueError, match="steady state"):
        MODEL.steady_state([110.0, 0.9 * y2_min])
    with pytest.raises(ValueError):
        MODEL.steady_state([110.0, 2.2, 1.0])


def test_simulation_agrees_with_solve_ivp():
    x0, _ = MODEL.steady_state([110.0, 2.2])
    run = simulate_against_solve_ivp(lambda builder: builder.AddSystem(VanDeVusse()), MODEL,
                                     x0, [15.0, 108.0], 0.05, max_step=1e-3)  # 0.05 h
    assert np.max(np.abs(run.x_reference - x0)) > 1e-2  # it moved
    np.testing.assert_allclose(run.y, MODEL.h(run.x))


def test_default_initial_state_is_the_first_set_point():
    plant = VanDeVusse()
    context = plant.CreateDefaultContext()
    np.testing.assert_allclose(plant.get_output_port_y().Eval(context), [110.0, 2.2])


def test_bounds_and_names():
    np.testing.assert_array_equal(MODEL.state_bounds.lower, [2.0, -np.inf, -np.inf])
    np.testing.assert_array_equal(MODEL.state_bounds.upper, [10.0, np.inf, np.inf])
    np.testing.assert_array_equal(MODEL.input_bounds.lower, [0.0, 106.2])
    np.testing.assert_array_equal(MODEL.input_bounds.upper, [np.inf, 115.0])
    assert MODEL.state_names == ("c_A", "c_B", "T") and MODEL.input_names == ("u1", "u2")


@pytest.mark.parametrize("field", ["alpha", "delta", "c_in", "k10", "k20", "E1", "E2", "T0"])
def test_parameters_refuse_nonpositive_values(field):
    with pytest.raises(ValueError, match=field):
        VanDeVusseParameters(**{field: 0.0})
    with pytest.raises(ValueError, match=field):
        VanDeVusseParameters(**{field: -2.0})


def test_parameters_refuse_nan_and_are_frozen():
    with pytest.raises(ValueError, match="H_AD"):
        VanDeVusseParameters(H_AD=np.inf)
    with pytest.raises(ValueError, match="T_in"):
        VanDeVusseParameters(T_in=np.nan)
    with pytest.raises(dataclasses.FrozenInstanceError):
        VanDeVusseParameters().alpha = 1.0


def test_shapes_and_nan_are_refused():
    with pytest.raises(ValueError, match="3 entries"):
        MODEL.check_state([3.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        MODEL.check_state([3.0, np.nan, 110.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.f([3.0, 1.0, 110.0], [10.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.h([3.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        MODEL.output_jacobian(np.zeros((4, 2)))
