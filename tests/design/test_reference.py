"""The CSTR reference of Section 3.5.5 by system inversion (Assumption 3.2)."""

import numpy as np
import pytest

from drake_mpfc.design.reference import FlatOutputTransition, Reference, Smoothstep
from drake_mpfc.plants.cstr import CstrModel
from drake_mpfc.thesis.cstr import cstr_reference

T_END = 18.0


@pytest.fixture(scope="module", params=[7, 5], ids=["C3", "C2"])
def reference(request):
    return cstr_reference(degree=request.param)


def test_state_derivative_is_the_dynamics(reference):
    """x_r' from Taylor arithmetic on x = χ(c_A, c_A') equals f(x_r, u_r) (3.13 with e = 0)."""
    t = np.linspace(-1.0, 20.0, 4201)
    x, u = reference.state_and_input(t)
    rhs = reference.model.f(x, u)
    x_dot = reference.state_derivative(t)
    assert np.max(np.abs(x_dot - rhs)) < 1e-9
    assert np.max(np.abs(x_dot[:, 1])) > 0.1  # the check is not 0 = 0


def test_state_derivative_matches_finite_differences(reference):
    t = np.linspace(0.5, 17.5, 341)
    h = 1e-4
    fd = (reference.state(t + h) - reference.state(t - h)) / (2 * h)
    assert np.allclose(reference.state_derivative(t), fd, rtol=0, atol=1e-6)


def test_state_map_agrees_with_the_inversion(reference):
    t = np.linspace(0.0, T_END, 901)
    assert np.allclose(reference.state_from_map(t), reference.state(t), rtol=1e-13, atol=0)


def test_steady_before_0_and_after_T(reference):
    model = reference.model
    before, after = np.array([-5.0, -1e-3, 0.0]), np.array([T_END, T_END + 1e-3, 100.0])
    for t, end in ((before, 0.0), (after, T_END)):
        x, u = reference.state_and_input(t)
        assert np.all(x == reference.state(end)) and np.all(u == reference.input(end))
        assert np.max(np.abs(model.f(x, u))) < 1e-10
        assert np.all(reference.state_derivative(t) == 0.0)
    # Smooth arrival: x_r(T - h) - x_r(T) = O(h^(m+1)) with m the smoothness of c_A.
    m = reference.flat_output.smoothstep.smoothness
    for h in (1e-1, 1e-2):
        gap = np.abs(reference.state(T_END - h) - reference.state(T_END))
        assert np.all(gap <= 10 * np.abs(reference.state(0.0) - reference.state(T_END))
                      * (h / T_END) ** m)


def test_end_points_match_the_data_sheet(reference):
    x0, u0 = reference.state_and_input(0.0)
    x1, u1 = reference.state_and_input(T_END)
    assert np.allclose(x0, [0.6, 344.4], atol=[1e-12, 0.05])
    assert np.allclose(x1, [0.45, 352.8], atol=[1e-12, 0.05])
    assert abs(u0[0] - 301.7) < 0.05 and abs(u1[0] - 299.2) < 0.05
    assert reference.T == T_END


def test_inside_the_constraints(reference):
    t = np.linspace(0.0, T_END, 18001)
    x, u = reference.state_and_input(t)
    assert np.all((x[:, 0] > 0.1) & (x[:, 0] < 0.9))
    assert np.all((x[:, 1] > 300.0) & (x[:, 1] < 400.0))
    assert np.all((u[:, 0] > 270.0) & (u[:, 0] < 350.0))
    # monotone transition of the flat output
    assert np.all(np.diff(x[:, 0]) <= 1e-14)


@pytest.mark.parametrize("degree", [3, 5, 7, 9])
def test_smoothstep_boundary_derivatives(degree):
    s = Smoothstep(degree)
    m = s.smoothness
    assert m == (degree - 1) // 2
    tau = np.array([0.0, 1.0])
    inner = s._derivs  # the polynomial and its derivatives
    assert inner[0](0.0) == pytest.approx(0.0) and inner[0](1.0) == pytest.approx(1.0)
    for j in range(1, m + 1):
        assert np.allclose(inner[j](tau), 0.0, atol=1e-10)
    assert not np.allclose(inner[m + 1](tau), 0.0)
    grid = np.linspace(0.0, 1.0, 1001)
    values = s.derivatives(grid, 1)
    assert np.all(np.diff(values[0]) >= 0) and np.all(values[1] >= -1e-12)
    h = 1e-6
    fd = (s.derivatives(grid[1:-1] + h, 0)[0] - s.derivatives(grid[1:-1] - h, 0)[0]) / (2 * h)
    assert np.allclose(values[1, 1:-1], fd, atol=1e-7)
    outside = s.derivatives(np.array([-0.5, 1.5]), 3)
    assert np.allclose(outside[0], [0.0, 1.0]) and np.all(outside[1:] == 0)


def test_transition_vectorised_shapes():
    y = FlatOutputTransition([0.0, 1.0], [1.0, 3.0], 2.0).derivatives(np.zeros((4, 3)), 2)
    assert y.shape == (3, 4, 3, 2)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="odd"):
        Smoothstep(4)
    with pytest.raises(ValueError, match="duration"):
        FlatOutputTransition(0.6, 0.45, 0.0)
    with pytest.raises(ValueError, match="smoothstep degree"):
        cstr_reference(degree=3)  # C¹ c_A: u_r would jump
    with pytest.raises(ValueError, match="interior"):
        cstr_reference(c_A_end=0.05)  # leaves c_A >= 0.1
    with pytest.raises(ValueError, match="k\\(c_A, T\\) > 0"):
        cstr_reference(c_A_start=0.45, c_A_end=0.6, duration=0.05)  # c_A' too fast
    with pytest.raises(TypeError):
        cstr_reference(model=object())


def test_reference_rejects_a_non_steady_end():
    model = CstrModel()
    transition = FlatOutputTransition(0.6, 0.45, 18.0)

    def inverse(y):  # T_C shifted by 1 K: ends are no equilibria
        x, u = model.flat_inverse(y[0, ..., 0], y[1, ..., 0], y[2, ..., 0])
        return x, u + 1.0

    with pytest.raises(ValueError, match="steady state"):
        Reference(model, transition, inverse, lambda y: [y[0][..., 0], y[0][..., 0]], order=2)
