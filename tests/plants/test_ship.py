"""The ship (4.6): model, Jacobians, output map, LeafSystem."""

import dataclasses

import numpy as np
import pytest

from drake_mpfc.plants.ship import Ship, ShipModel, ShipParameters
from drake_mpfc.testing import (
    check_model_jacobians,
    check_vectorised,
    random_points,
    simulate_against_solve_ivp,
)

MODEL = ShipModel()
STATES = ([-1e3, -1e3, -np.pi, -0.05], [1e4, 1e3, np.pi, 0.05])


def test_jacobians_match_finite_differences():
    check_model_jacobians(MODEL, *random_points(MODEL, 200, 0, STATES))


def test_output_is_the_position():
    x, _ = random_points(MODEL, 200, 1, STATES)
    y, C = MODEL.h(x), MODEL.output_jacobian(x)
    assert y.shape == (200, 2) and C.shape == (200, 2, 4)
    np.testing.assert_array_equal(y, x[:, :2])
    np.testing.assert_array_equal(C, np.broadcast_to(np.eye(2, 4), (200, 2, 4)))


def test_vectorised_equals_per_sample():
    x, u = random_points(MODEL, 12, 2, STATES)
    x, u = x.reshape(3, 4, 4), u.reshape(3, 4, 1)
    check_vectorised(MODEL, x, u)
    np.testing.assert_array_equal(MODEL.h(x), x[..., :2])


def test_right_hand_side_at_a_point():
    x, u = np.array([1.0, 2.0, 0.3, 0.01]), np.array([0.5])
    w, L, K, tau = 10.0, 3.92, -0.036, 22.32
    expected = [w * np.cos(0.3) - L * w * 0.01 * np.sin(0.3),
                w * np.sin(0.3) + L * w * 0.01 * np.cos(0.3), 0.01, (-0.01 + K * 0.5) / tau]
    np.testing.assert_allclose(MODEL.f(x, u), expected, rtol=1e-14)


def test_simulation_agrees_with_solve_ivp():
    x0, u = np.array([0.0, 10.0, 0.1, 0.0]), np.array([0.5])
    run = simulate_against_solve_ivp(lambda builder: builder.AddSystem(Ship()), MODEL, x0, u,
                                     30.0, max_step=1.0)
    np.testing.assert_array_equal(run.y, run.x[:2])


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
