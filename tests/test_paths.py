"""Paths: exact derivatives, domains, closest point (5.7), splines (the thesis's paths as data)."""

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

from drake_mpfc.paths import FunctionPath, SplinePath
from drake_mpfc.thesis.car import car_path
from drake_mpfc.thesis.robot import robot_path
from drake_mpfc.thesis.ship import ship_path
from drake_mpfc.thesis.van_de_vusse import vdv_path_p1, vdv_path_p2


def _spiral(num=60):
    phi = np.linspace(0.0, 6.0 * np.pi, num)
    r = 1.0 + 0.5 * phi
    return np.c_[r * np.cos(phi), r * np.sin(phi)]


PATHS = {
    "car": car_path,
    "robot": robot_path,
    "ship": ship_path,
    "vdv_p1": vdv_path_p1,
    "vdv_p2": vdv_path_p2,
    "spiral": lambda: SplinePath(_spiral()),
    "function": lambda: FunctionPath(
        lambda t: (np.exp(-t) * np.cos(3 * t), np.log(2 + t) * np.sqrt(1 + t * t), np.tan(t / 2)),
        (-1.0, 1.5),
    ),
}


@pytest.fixture(scope="module", params=list(PATHS))
def path(request):
    return PATHS[request.param]()


def test_derivatives_match_central_differences(path):
    theta0, theta1 = path.domain
    h = 1e-5 * (theta1 - theta0)
    theta = np.linspace(theta0 + 2 * h, theta1 - 2 * h, 57)
    d = path.derivatives(theta, 4)
    fd = (path.derivatives(theta + h, 3) - path.derivatives(theta - h, 3)) / (2 * h)
    scale = 1e-6 * (1.0 + np.abs(d[1:]).max(axis=1, keepdims=True))
    np.testing.assert_array_less(np.abs(fd - d[1:]), np.broadcast_to(scale, fd.shape))


def test_vectorised_shapes(path):
    n, (theta0, theta1) = path.dim, path.domain
    grid = np.linspace(theta0, theta1, 6).reshape(2, 3)
    assert path.derivatives(theta0, 4).shape == (5, n)
    assert path.derivatives(grid[0], 2).shape == (3, 3, n)
    d = path.derivatives(grid, 3)
    assert d.shape == (4, 2, 3, n)
    assert path(grid).shape == (2, 3, n) and path(theta1).shape == (n,)
    np.testing.assert_allclose(d[:, 1, 2], path.derivatives(grid[1, 2], 3), rtol=1e-12)
    np.testing.assert_array_equal(path.derivatives(grid, 0)[0], path(grid))


def test_domain_and_nan_raise(path):
    theta0, theta1 = path.domain
    span = theta1 - theta0
    for bad in (theta0 - 1e-3 * span, theta1 + 1e-3 * span, np.nan, np.inf):
        with pytest.raises(ValueError, match="domain"):
            path.derivatives(np.array([theta0, bad]), 1)
    np.testing.assert_allclose(path(theta1 + 1e-10 * (1 + abs(theta1))), path(theta1))
    with pytest.raises(ValueError):
        path.derivatives(theta0, -1)


def test_closest_parameter_agrees_with_dense_grid(path):
    rng = np.random.default_rng(0)
    grid = np.linspace(*path.domain, 200001)
    points = path(grid)
    lo, hi = points.min(0), points.max(0)
    w = rng.uniform(0.5, 2.0, path.dim)
    for y in rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), (5, path.dim)):
        f = np.sum(w * (y - points) ** 2, -1)
        theta = path.closest_parameter(y, weights=w)
        f_star = np.sum(w * (y - path(theta)) ** 2)
        assert f_star <= f.min() + 1e-9 * (1.0 + f.min())


def test_check_regular_reports_speed(path):
    assert path.check_regular() > 0.0


def test_returned_arrays_do_not_alias_the_memo(path):
    theta = np.linspace(*path.domain, 7)
    first = path.derivatives(theta, 3)
    expected = path._derivatives(theta, 3)  # bypasses the memo
    np.testing.assert_array_equal(first, expected)
    first[...] = np.nan  # a caller writing into its result
    np.testing.assert_array_equal(path.derivatives(theta, 3), expected)
    low = path.derivatives(theta, 1)  # served by the order-3 result
    np.testing.assert_array_equal(low, expected[:2])
    low += 1.0
    np.testing.assert_array_equal(path.derivatives(theta, 3), expected)
    theta[0] = theta[1]  # the memo keys on the values of θ, not on the array
    np.testing.assert_array_equal(path.derivatives(theta, 3)[:, 0], expected[:, 1])
    np.testing.assert_array_equal(
        path.derivatives(theta[1:].reshape(2, 3), 2)[:, 1, 2], expected[:3, 6]
    )
    for shift in np.linspace(0.0, 1e-3, 12):  # more θ than remembered: still right
        th = np.clip(theta + shift * (path.domain[1] - path.domain[0]), *path.domain)
        np.testing.assert_array_equal(path.derivatives(th, 2), path._derivatives(th, 2))


# --- FunctionPath -----------------------------------------------------------------------------


def _reference_derivatives(fn, theta, order):
    """p, ..., p^(order) at θ, shape (order+1, len(θ), n), by CasADi's repeated differentiation
    of the components fn(t) on a symbol t."""
    t = ca.SX.sym("t")
    d = [ca.vertcat(*fn(t))]
    for _ in range(order):
        d.append(ca.jacobian(d[-1], t))
    f = ca.Function("f", [t], d)
    return np.array([[np.asarray(v).ravel() for v in f(float(th))] for th in theta]).swapaxes(0, 1)


def _vdv_p2(t):
    k1 = 1.287e12 * ca.exp(-9758.3 / (t + 273.15))
    k2 = 9.043e9 * ca.exp(-8560.0 / (t + 273.15))
    return t, 2.0 * ca.sqrt((k1 + 5.1 * k2) / k1)


def _car(t):  # (5.14) as printed, |θ| = -θ on θ <= 0
    rho = -6.0 * ca.log(20.0 / (5.0 - t)) * ca.sin(0.35 * t)
    return t, rho, ca.atan(ca.jacobian(rho, t))


REFERENCE_FORMULAS = {  # the thesis's formulas, written independently of paths.py
    "car": _car,
    "robot": lambda t: (t - np.pi / 3, 5.0 * ca.cos(0.6 * (t - np.pi / 3))),
    "ship": lambda t: (t, -1e3 * ca.sin(-1.5e-3 * t)),
    "vdv_p1": lambda t: (110.0 + 0.0 * t, t),
    "vdv_p2": _vdv_p2,
    "function": lambda t: (
        ca.exp(-t) * ca.cos(3 * t),
        ca.log(2 + t) * ca.sqrt(1 + t * t),
        ca.tan(t / 2),
    ),
}


@pytest.mark.parametrize("name", list(REFERENCE_FORMULAS))
def test_function_path_derivatives_exact(name):
    path = PATHS[name]()
    theta = np.linspace(*path.domain, 9)
    d = path.derivatives(theta, 4)
    ref = _reference_derivatives(REFERENCE_FORMULAS[name], theta, 4)
    # Rounding relative to each order and component; Van de Vusse P2 loses about a digit per
    # order (k2 / k1 is nearly constant), to ~3e-12 at the 4th derivative.
    scale = np.abs(ref).max(axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(d - ref), np.broadcast_to(1e-11 * scale + 1e-300, d.shape))


def test_non_regular_function_path_refused():
    with pytest.raises(ValueError, match="not regular"):
        FunctionPath(lambda t: (t**3, t**3), (-1.0, 1.0))
    with pytest.raises(ValueError, match="not regular"):
        FunctionPath(lambda t: (t**3, t**3), (-1.0, 0.7))  # zero speed between grid points


def test_function_path_bad_input():
    with pytest.raises(ValueError):
        FunctionPath(lambda t: (t, t), (1.0, 0.0))
    with pytest.raises(ValueError):
        FunctionPath(lambda t: (t, t), (0.0, 1.0), dim=3)
    with pytest.raises(TypeError):
        FunctionPath(lambda t: (t, np.arcsin(t)), (0.0, 0.5))
    with pytest.raises(ValueError, match="not finite"), np.errstate(all="ignore"):
        FunctionPath(lambda t: (t, np.sqrt(t)), (-1.0, 1.0))


# --- closest point (5.7) ----------------------------------------------------------------------


def _local_from_middle(path, y):
    res = minimize(
        lambda t: np.sum((y - path(t[0])) ** 2), [np.mean(path.domain)], bounds=[path.domain]
    )
    return res.x[0]


def test_closest_parameter_is_global_robot():
    path, y = robot_path(), np.array([-6.3, -1.0])
    assert path.closest_parameter(y) == pytest.approx(-5.3)  # the start of the path
    assert _local_from_middle(path, y) > -3.0  # a local search from the middle stays on the
    #                                            rising branch


def test_closest_parameter_is_global_spiral():
    path, y = SplinePath(_spiral()), np.array([-3.0, 0.5])
    theta = path.closest_parameter(y)
    local = _local_from_middle(path, y)
    f = lambda t: np.sum((y - path(t)) ** 2, -1)  # noqa: E731
    assert f(theta) < f(local) - 0.1
    grid = np.linspace(*path.domain, 400001)
    assert theta == pytest.approx(grid[np.argmin(f(grid))], abs=1e-3)
    assert path.derivatives(theta, 1)[1] @ (y - path(theta)) == pytest.approx(0.0, abs=1e-9)


def test_closest_parameter_ties_and_input():
    parabola = FunctionPath(lambda t: (t, t * t), (-1.0, 1.0))
    assert parabola.closest_parameter([0.0, 1.0]) == pytest.approx(-np.sqrt(0.5), abs=1e-12)
    circle = FunctionPath(lambda t: (np.cos(t), np.sin(t)), (-np.pi / 2, np.pi / 2))
    assert circle.closest_parameter([0.0, 0.0]) == -np.pi / 2
    assert parabola.closest_parameter([0.3, 5.0], weights=[1.0, 0.0]) == pytest.approx(0.3)
    for y, w in (
        ([0.0], None),
        ([0.0, 1.0, 2.0], None),
        ([np.nan, 0.0], None),
        ([0.0, 0.0], [1.0, -1.0]),
        ([0.0, 0.0], [0.0, 0.0]),
        ([0.0, 0.0], [1.0]),
    ):
        with pytest.raises(ValueError):
            parabola.closest_parameter(y, weights=w)


# --- SplinePath -------------------------------------------------------------------------------


def test_spline_interpolates_with_chord_length_ending_at_zero():
    w = _spiral()
    path = SplinePath(w)
    length = np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1))
    assert path.domain == pytest.approx((-length, 0.0))
    np.testing.assert_allclose(path(path.theta), w, atol=1e-10)
    np.testing.assert_allclose(
        np.linalg.norm(path.derivatives(path.theta, 1)[1], axis=-1), 1.0, atol=0.05
    )
    theta = np.linspace(0.0, 3.0, len(w)) ** 2
    path = SplinePath(w, theta=theta)
    assert path.domain == (0.0, 9.0)
    np.testing.assert_allclose(path(theta), w, atol=1e-10)


def test_spline_is_c4_across_knots():
    path = SplinePath(_spiral(12))
    knots, eps = path.theta[1:-1], 1e-7
    left, right = path.derivatives(knots - eps, 4), path.derivatives(knots + eps, 4)
    scale = np.abs(path.derivatives(path.theta, 5)).max(axis=(1, 2))
    for k in range(5):  # a jump in p^(k) would be O(1), continuity leaves O(eps) differences
        assert np.abs(left[k] - right[k]).max() <= 10 * eps * scale[min(k + 1, 5)] + 1e-9


@pytest.mark.parametrize("m", [2, 3, 4, 5])
def test_spline_through_few_waypoints_has_degree_m_minus_1(m):
    x = np.linspace(0.0, 4.0, m)
    w = np.c_[x, np.sin(0.5 * x)]
    path = SplinePath(w)
    assert path.degree == m - 1
    np.testing.assert_allclose(path(path.theta), w, atol=1e-10)
    # a polynomial of degree m - 1 through m points: its m-th derivative vanishes
    th = np.linspace(*path.domain, 7)
    np.testing.assert_allclose(path.derivatives(th, m)[m], 0.0, atol=1e-12)
    assert np.abs(path.derivatives(th, m - 1)[m - 1]).max() > 0


def test_spline_refuses_bad_input():
    w = _spiral(8)
    with pytest.raises(ValueError, match="at least 2 waypoints, got 1"):
        SplinePath(w[:1])
    with pytest.raises(ValueError, match=r"finite; rows \[2\]"):
        SplinePath(np.where(np.arange(16).reshape(8, 2) == 5, np.nan, w))
    with pytest.raises(ValueError, match="coincide"):
        SplinePath(np.insert(w, 3, w[3], axis=0))
    with pytest.raises(ValueError, match="increasing"):
        SplinePath(w, theta=[0, 1, 2, 3, 3, 4, 5, 6])
    with pytest.raises(ValueError):
        SplinePath(w, theta=np.arange(7.0))
    with pytest.raises(ValueError):
        SplinePath(np.where(np.arange(16).reshape(8, 2) == 5, np.nan, w))
    with pytest.raises(ValueError):
        SplinePath(w[:, 0])
