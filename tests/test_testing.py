"""The model checks of drake_mpfc.testing pass on right models and fail on wrong ones."""

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.plants.ship import Ship, ShipModel, ShipParameters
from drake_mpfc.testing import (
    assert_jacobian_close,
    central_differences,
    check_model_jacobians,
    check_vectorised,
    random_points,
    simulate_against_solve_ivp,
)


class Pendulum(PlantModel):
    """theta'' = -sin theta + u with output y = sin theta (ny = 1)."""

    nx, nu, ny = 2, 1, 1
    state_names, input_names = ("theta", "omega"), ("u",)
    state_bounds = Box([-np.pi, -2.0], [np.pi, 2.0])
    input_bounds = Box([-1.0], [1.0])

    def f(self, x, u):
        x, u = self.broadcast(x, u)
        return np.stack([x[..., 1], -np.sin(x[..., 0]) + u[..., 0]], axis=-1)

    def jacobians(self, x, u):
        x, u = self.broadcast(x, u)
        A = np.zeros(x.shape[:-1] + (2, 2))
        A[..., 0, 1] = 1.0
        A[..., 1, 0] = -np.cos(x[..., 0])
        B = np.zeros(x.shape[:-1] + (2, 1))
        B[..., 1, 0] = 1.0
        return A, B

    def h(self, x):
        return np.sin(np.asarray(x, dtype=float)[..., :1])

    def output_jacobian(self, x):
        x = np.asarray(x, dtype=float)
        C = np.zeros(x.shape[:-1] + (1, 2))
        C[..., 0, 0] = np.cos(x[..., 0])
        return C


class WrongA(Pendulum):
    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        A[..., 1, 0] *= 1.0 + 1e-4  # a relative error far above the check's 1e-6
        return A, B


class WrongOutputJacobian(Pendulum):
    def output_jacobian(self, x):
        return -super().output_jacobian(x)


class WrongLinearize(Pendulum):
    def linearize(self, x, u):
        A, B = self.jacobians(x, u)
        return self.f(x, u), A, 2.0 * B


class WrongShape(Pendulum):
    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        return A, B[..., 0]


class BatchDependent(Pendulum):
    """A batch mean slipped into f: exact for one sample, wrong in a batch."""

    def f(self, x, u):
        x, u = self.broadcast(x, u)
        return super().f(x, u) + (u - np.mean(u))


MODEL = Pendulum()


def test_central_differences_of_a_known_map():
    w = np.random.default_rng(0).uniform(-2.0, 2.0, size=(4, 5, 2))
    J = central_differences(lambda w: np.stack([np.sin(w[..., 0]) * w[..., 1],
                                                w[..., 0] ** 3], axis=-1), w)
    assert J.shape == (4, 5, 2, 2)
    exact = np.zeros((4, 5, 2, 2))
    exact[..., 0, 0] = np.cos(w[..., 0]) * w[..., 1]
    exact[..., 0, 1] = np.sin(w[..., 0])
    exact[..., 1, 0] = 3.0 * w[..., 0] ** 2
    # Central differences err by O(rel^2) = 1e-12 relative to the scale of w.
    np.testing.assert_allclose(J, exact, rtol=0, atol=1e-8)


def test_assert_jacobian_close_scales_with_the_matrix():
    J = np.array([[[100.0, 0.0], [1.0, 2.0]]])
    assert_jacobian_close(J, J + 5e-5)  # 5e-5 <= 1e-6 (|J| + 100)
    with pytest.raises(AssertionError, match=r"worst at \(0, 0, 1\)"):
        assert_jacobian_close(J, J + np.array([[[0.0, 3e-4], [0.0, 0.0]]]))
    with pytest.raises(AssertionError, match="shape"):
        assert_jacobian_close(J, J[0])
    with pytest.raises(AssertionError):  # a vanishing Jacobian admits no error at all
        assert_jacobian_close(np.zeros((2, 2)), np.full((2, 2), 1e-12))


def test_random_points_lie_in_the_boxes_and_repeat():
    x, u = random_points(MODEL, 500, 3)
    assert x.shape == (500, 2) and u.shape == (500, 1)
    assert np.all(MODEL.state_bounds.violation(x) == 0.0)
    assert np.all(MODEL.input_bounds.violation(u) == 0.0)
    np.testing.assert_array_equal(random_points(MODEL, 500, np.random.default_rng(3))[0], x)
    x, _ = random_points(MODEL, 100, 0, state_box=([0.0, 5.0], [0.1, 6.0]))
    assert np.all((x >= [0.0, 5.0]) & (x <= [0.1, 6.0]))
    with pytest.raises(ValueError, match="finite"):
        random_points(ShipModel(), 10)  # the ship's states are unbounded
    with pytest.raises(ValueError, match="components"):
        random_points(MODEL, 10, input_box=([0.0, 0.0], [1.0, 1.0]))


def test_check_model_jacobians_passes_right_models():
    x, u = random_points(MODEL, 50, 1)
    check_model_jacobians(MODEL, x, u)
    check_model_jacobians(MODEL, x.reshape(5, 10, 2), u[0])  # one input for all states


@pytest.mark.parametrize("wrong", [WrongA(), WrongOutputJacobian(), WrongLinearize(),
                                   WrongShape()], ids=type)
def test_check_model_jacobians_detects_wrong_jacobians(wrong):
    x, u = random_points(MODEL, 50, 1)
    with pytest.raises(AssertionError):
        check_model_jacobians(wrong, x, u)


def test_check_vectorised():
    x, u = random_points(MODEL, 12, 2)
    check_vectorised(MODEL, x.reshape(3, 4, 2), u.reshape(3, 4, 1))
    with pytest.raises(AssertionError, match=r"f\[0\] of the batch"):
        check_vectorised(BatchDependent(), x.reshape(3, 4, 2), u.reshape(3, 4, 1))
    with pytest.raises(ValueError, match="leading axis"):
        check_vectorised(MODEL, x[0], u[0])


def test_simulate_against_solve_ivp():
    x0, u = np.array([0.0, 10.0, 0.1, 0.0]), np.array([0.5])
    run = simulate_against_solve_ivp(lambda builder: builder.AddSystem(Ship()), ShipModel(),
                                     x0, u, 10.0, max_step=1.0)
    np.testing.assert_allclose(run.x, run.x_reference, rtol=1e-6)
    np.testing.assert_array_equal(run.y, run.x[:2])
    # A plant that is not the model: the ship at half speed.
    slow = ShipModel(ShipParameters(w=5.0))
    with pytest.raises(AssertionError, match="solve_ivp"):
        simulate_against_solve_ivp(lambda builder: builder.AddSystem(Ship(slow)), ShipModel(),
                                   x0, u, 10.0, max_step=1.0)
