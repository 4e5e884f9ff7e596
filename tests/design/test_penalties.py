"""End penalties (5.12), Lemma 5.1, the check of (5.12a) along a path, (3.45), (3.50)."""

import numpy as np
import pytest

from drake_mpfc.design.penalties import (
    LevelSetEndPenalty,
    PowerEndPenalty,
    SumOfEndPenalties,
    admissible_eta,
    end_penalty_eta_range,
    path_following_profile,
    quadratic_tracking_end_penalty,
)
from drake_mpfc.thesis.car import car_path, car_stage_cost
from drake_mpfc.timing import FirstOrderTimingLaw

LAM = 1e-3  # λ = +1e-3 (docs/thesis_examples.md, erratum ER6: the thesis prints -1e-3)


def _fd(fun, x, h=1e-6):
    return (fun(x + h) - fun(x - h)) / (2 * h)


# -- E_k and superposition -------------------------------------------------------------------

@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_power_penalty_derivatives_match_finite_differences(k):
    E = PowerEndPenalty(3.7, k)
    th = np.linspace(-2.0, -0.1, 7)
    assert np.allclose(E.gradient(th), _fd(E.value, th), rtol=1e-7, atol=1e-9)
    assert np.allclose(E.hessian(th), _fd(E.gradient, th), rtol=1e-7, atol=1e-9)
    # (5.12b): E_k >= 0, decreasing on θ < 0, zero at the end.
    assert np.all(E.value(th) > 0) and np.all(E.gradient(th) < 0) and E.value(0.0) == 0
    assert E.value(np.zeros((2, 3))).shape == (2, 3)


def test_power_penalty_terminal_cost_on_augmented_state():
    E = PowerEndPenalty(450.0, 2)
    tc = E.as_terminal_cost(theta_index=3, nx_aug=4)
    x = np.array([1.0, -2.0, 0.3, -4.0])
    v, g, H = tc.fun(x)
    assert v == pytest.approx(225.0 * 16.0)
    num = np.array([(tc.fun(x + 1e-6 * e)[0] - tc.fun(x - 1e-6 * e)[0]) / 2e-6
                    for e in np.eye(4)])
    assert np.allclose(g, num, rtol=1e-7) and g[:3].tolist() == [0, 0, 0]
    assert H.shape == (4, 4) and H[3, 3] == pytest.approx(450.0) and np.count_nonzero(H) == 1
    with pytest.raises(ValueError):
        E.as_terminal_cost(4, 4)
    with pytest.raises(ValueError):
        tc.fun(np.zeros(3))


def test_superposition_is_the_weighted_sum():
    E1, E2 = PowerEndPenalty(2.0, 1), PowerEndPenalty(5.0, 2)
    S = SumOfEndPenalties([E1, E2], weights=[0.3, 0.8])
    th = np.linspace(-3, 0, 5)
    for name in ("value", "gradient", "hessian"):
        expect = 0.3 * getattr(E1, name)(th) + 0.8 * getattr(E2, name)(th)
        assert np.allclose(getattr(S, name)(th), expect)
    assert S.satisfies_lemma_5_1 and not SumOfEndPenalties([E1], [0.5]).satisfies_lemma_5_1


@pytest.mark.parametrize("eta, k", [(0.0, 1), (-1.0, 2), (np.nan, 1), (np.inf, 1),
                                    (1.0, 0), (1.0, 1.5), (1.0, True)])
def test_bad_penalty_parameters_refused(eta, k):
    with pytest.raises(ValueError):
        PowerEndPenalty(eta, k)


def test_bad_superposition_refused():
    E = PowerEndPenalty(1.0, 1)
    for weights in ([-1.0], [0.0], [1.0, 1.0]):
        with pytest.raises(ValueError):
            SumOfEndPenalties([E], weights)
    with pytest.raises(ValueError):
        SumOfEndPenalties([])


# -- the check (5.12a) along the path ---------------------------------------------------------


def test_profile_refuses_bad_inputs():
    path, F = car_path(), car_stage_cost()
    # The printed λ = -1e-3 with v = 0 moves backwards: Corollary 5.1 i) fails.
    with pytest.raises(ValueError, match="forward motion"):
        path_following_profile(path, FirstOrderTimingLaw(-1e-3), F)
    with pytest.raises(ValueError):
        path_following_profile(path, FirstOrderTimingLaw(LAM), F, theta_grid=[-31.0, -1.0])
    with pytest.raises(ValueError):
        path_following_profile(path, FirstOrderTimingLaw(LAM), F, theta_grid=[-1.0, -2.0])
    with pytest.raises(ValueError):
        end_penalty_eta_range(0, path, FirstOrderTimingLaw(LAM), F)
    with pytest.raises(ValueError):
        admissible_eta([1.0, 2.0], [-1.0])


def test_admissible_eta_interval():
    r = admissible_eta([2.0, 0.0, 1.0], [-1.0, 0.0, -4.0])
    assert (r.lower, r.upper, r.feasible) == (2.0, np.inf, True)
    assert not admissible_eta([1.0], [0.0]).feasible  # F > 0 where the rate vanishes
    assert not admissible_eta([1.0], [2.0]).feasible  # rate > 0: only η <= -1/2


# -- Chapter 3: E(t) of (3.45) and (3.50) ----------------------------------------------------

def _level_set_data(m=401, T=2.0):
    t = np.linspace(0, T, m)
    s = np.minimum(t, T)
    P = np.array([[[2 + np.sin(a), 0.3], [0.3, 1 + 0.5 * a]] for a in s])
    K = np.array([[[-1 - 0.5 * a, 0.3 * np.cos(a)]] for a in s])
    pi = 0.2 + 0.1 * s
    Q_F, R_F, Qt = np.array([[60.7, -6.5], [-6.5, 2.5]]), np.array([[1e-3]]), np.eye(2) * 3
    return t, pi, P, K, Q_F, R_F, Qt


def test_level_set_penalty_derivative_and_continuity():
    E = LevelSetEndPenalty(*_level_set_data(), alpha_hat=0.1)
    t = np.array([0.1, 0.77, 1.5, 2.5, 4.0])
    assert np.allclose(E.derivative(t), _fd(E, t, 1e-7), rtol=1e-5)  # (3.47)
    assert E(2.0 - 1e-12) == pytest.approx(E(2.0), rel=1e-9) == E.end_value
    assert E.derivative(2.0 - 1e-12) == pytest.approx(E.derivative(2.0), rel=1e-9)
    assert np.all(np.diff(E(np.linspace(0, 6, 50))) < 0) and E.beta >= 1 and E.gamma > 0
    tc = E.as_terminal_cost(1.0, 2)
    assert tc.fun(np.ones(2))[0] == pytest.approx(float(E(1.0)))
    with pytest.raises(ValueError):
        E(-0.1)


def test_level_set_penalty_bounds_the_cost_in_the_level_set():
    """(3.46): F(e, K e) <= α(t) - α^ on L~_t = {e^T (P+I) e <= π~²}; (3.48) follows."""
    data = _level_set_data()
    t, pi, P, K, Q_F, R_F, _ = data
    E = LevelSetEndPenalty(*data, alpha_hat=0.5)
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(200, 2))
    xi /= np.linalg.norm(xi, axis=1, keepdims=True)
    for i in range(0, t.size, 40):
        lam, V = np.linalg.eigh(P[i] + np.eye(2))
        e = pi[i] * xi @ (V / np.sqrt(lam)) @ V.T  # e = π~ S^-1 ξ
        w = e @ K[i].T
        F = np.einsum("ki,ij,kj->k", e, Q_F, e) + np.einsum("ki,ij,kj->k", w, R_F, w)
        assert F.max() <= E.alpha[i] - 0.5 + 1e-12
        assert E.derivative(t[i]) + F.max() <= -0.5 * E.beta + 1e-9  # (3.48)


def test_level_set_penalty_closed_form_for_constant_data():
    t, pi, P, K, Q_F, R_F, Qt = _level_set_data(m=11)
    P, K, pi = np.repeat(P[:1], 11, 0), np.repeat(K[:1], 11, 0), np.full(11, 0.3)
    E = LevelSetEndPenalty(t, pi, P, K, Q_F, R_F, Qt)
    a = E.alpha[0]
    assert np.allclose(E.alpha, a)
    assert E(0.5) == pytest.approx(a * E.beta * 1.5 + a * E.beta / (2 * E.gamma), rel=1e-12)
    assert E(3.0) == pytest.approx(E.end_value * np.exp(-2 * E.gamma), rel=1e-12)


def test_level_set_penalty_refuses_bad_data():
    t, pi, P, K, Q_F, R_F, Qt = _level_set_data(m=5)
    with pytest.raises(ValueError):
        LevelSetEndPenalty(t[::-1], pi, P, K, Q_F, R_F, Qt)
    with pytest.raises(ValueError):
        LevelSetEndPenalty(t, -pi, P, K, Q_F, R_F, Qt)
    with pytest.raises(ValueError):
        LevelSetEndPenalty(t, pi, P, K, Q_F, R_F, Qt, alpha_hat=-1.0)
    with pytest.raises(ValueError):
        LevelSetEndPenalty(t, pi, P[:, :, ::-1], K, Q_F, R_F, Qt)


def test_quadratic_tracking_end_penalty():
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    x_ref = np.array([0.5, 350.0])
    tc = quadratic_tracking_end_penalty(P, 4.0, x_ref)
    x = np.array([0.6, 352.0])
    v, g, H = tc.fun(x)
    e = x - x_ref
    assert v == pytest.approx(4.0 * e @ (P + np.eye(2)) @ e)
    num = np.array([(tc.fun(x + 1e-6 * d)[0] - tc.fun(x - 1e-6 * d)[0]) / 2e-6
                    for d in np.eye(2)])
    assert np.allclose(g, num, rtol=1e-6) and np.allclose(H, 8.0 * (P + np.eye(2)))
    assert tc.fun(x_ref)[0] == 0.0
    for bad in (dict(P=P, eta=-1.0), dict(P=[[1.0, 2.0], [0.0, 1.0]], eta=1.0),
                dict(P=P, eta=1.0, x_ref=[1.0])):
        with pytest.raises(ValueError):
            quadratic_tracking_end_penalty(**bad)
