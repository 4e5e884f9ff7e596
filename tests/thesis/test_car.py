"""The car of Section 5.1.4: path (5.14), exact inputs (Example 4.3), the check of (5.12a),
the data of Figs. 5.3 and 5.4."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drake_mpfc.design.penalties import (
    PowerEndPenalty,
    SumOfEndPenalties,
    end_penalty_eta_range,
)
from drake_mpfc.plants.car import CarModel
from drake_mpfc.thesis.car import (
    CAR_Q_HAT,
    CAR_R,
    car_example_profile,
    car_fig_5_3_data,
    car_fig_5_4_data,
    car_input_offset,
    car_path,
    car_path_following_inputs,
    car_stage_cost,
)
from drake_mpfc.timing import FirstOrderTimingLaw

LAM = 1e-3  # λ = +1e-3 (docs/thesis_examples.md, erratum ER6: the thesis prints -1e-3)
Q_HAT_UNSCALED = np.diag([1e4, 1e5, 1e4, 1.0 / 16.0])  # Q^ of 5.1.4 without the factor 8


# -- exact path-following inputs of the car (Example 4.3) ------------------------------------

def test_car_inputs_are_example_4_3():
    path = car_path()
    th = np.linspace(-30, 0, 101)
    d = path.derivatives(th, 2)
    r1, r2 = d[1][:, 1], d[2][:, 1]
    u = car_path_following_inputs(path, th, 0.7)
    assert np.allclose(u[:, 0], 0.7 * np.sqrt(1 + r1**2), rtol=1e-13)
    assert np.allclose(u[:, 1], np.arctan((1 + r1**2) ** -1.5 * r2), rtol=1e-12, atol=1e-15)
    # ũ2 = u2_P(0) ≈ -0.0288 (Section 5.1.4).
    assert car_input_offset(path) == pytest.approx([0.0, -0.0288], abs=5e-5)


@pytest.mark.parametrize("v", [0.0, 1.0])
def test_car_inputs_reproduce_the_path(v):
    """Car (5.13) under u_P(θ, θ') with θ' = -λθ + v from p(θ0) stays on p(θ(t))."""
    path, car, law = car_path(), CarModel(), FirstOrderTimingLaw(LAM)

    def rhs(t, s):
        th = s[3]
        g = float(law.g(th, v))
        return np.r_[car.f(s[:3], car_path_following_inputs(path, th, g)), g]

    th0 = path.domain[0]
    s0 = np.r_[path(th0), th0]  # p(θ0) = (θ0, ρ(θ0), arctan ρ'(θ0))
    sol = solve_ivp(rhs, (0, 20), s0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True)
    t = np.linspace(0, 20, 401)
    s = sol.sol(t)
    err = np.abs(s[:3].T - path(s[3])).max()
    assert sol.success and err < 1e-6
    assert s[3, -1] - th0 > (0.5 if v else 0.01)  # it moved along the path


def test_car_inputs_refuse_theta_outside_domain():
    with pytest.raises(ValueError):
        car_path_following_inputs(car_path(), 0.5, 1.0)
    with pytest.raises(ValueError):
        car_path_following_inputs(car_path(), -1.0, np.nan)


# -- the check (5.12a) along the path (Section 5.1.4) ----------------------------------------

def _eta_bound_5_12a(k, q_hat, lam, num=3001):
    """(5.12a) written out independently: max -(q^ θ² + ||u_P - ũ||²_R) / (g (-1)^k θ^(k-1))."""
    path = car_path()
    th = np.linspace(-30, 0, num)[:-1]
    d = path.derivatives(np.r_[th, 0.0], 2)
    r1, r2 = d[1][:, 1], d[2][:, 1]
    u2 = np.arctan(r2 / (1 + r1**2) ** 1.5)
    g = -lam * th
    u1 = g * np.sqrt(1 + r1[:-1] ** 2)
    num_ = q_hat * th**2 + 10 * u1**2 + 10 * (u2[:-1] - u2[-1]) ** 2
    return np.max(-num_ / (g * (-1.0) ** k * th ** (k - 1)))


def test_eta_range_matches_corollary_5_1_and_is_sharp():
    prof = car_example_profile()
    for k, q_hat in ((1, 0.5), (2, 0.5)):
        rng = prof.eta_range(k)
        assert rng.upper == np.inf and rng.theta_lower is not None
        assert rng.lower == pytest.approx(_eta_bound_5_12a(k, q_hat, LAM), rel=1e-12)
        just_above = PowerEndPenalty(rng.lower * (1 + 1e-9), k)
        just_below = PowerEndPenalty(rng.lower * (1 - 1e-3), k)
        assert prof.satisfies(just_above) and not prof.satisfies(just_below)
        assert not rng.contains(1.0)


def test_thesis_weights_as_printed_do_not_admit_the_thesis_penalties():
    """With Q^ = 8 diag(1e4, 1e5, 1e4, 1/16), q^ = 1/2 and v = 0, the θ term alone needs
    η >= q^ |θ0| / λ = 15000 for k = 1 and η >= q^ / λ = 500 for k = 2: the thesis's
    E1 = -1900 θ (η = 1900) and E2 = (450/2) θ² (η = 450) violate (5.12a)."""
    prof = car_example_profile()
    r1, r2 = prof.eta_range(1), prof.eta_range(2)
    assert r1.lower >= 0.5 * 30 / LAM and r1.theta_lower == -30.0
    assert r2.lower >= 0.5 / LAM
    assert not r1.contains(1900.0) and not r2.contains(450.0)
    assert not prof.satisfies(PowerEndPenalty(1900.0, 1))


def test_thesis_penalties_hold_with_q_hat_one_sixteenth():
    """Without the factor 8 (q^ = 1/16) the bounds are 1875 < η1 <= 1900 and η2 <= 450,
    i.e. the thesis's E1 and E2 are tight round-ups; η = 225 (E2 = 112.5 θ²) is too small."""
    prof = car_example_profile(Q_hat=Q_HAT_UNSCALED)
    r1, r2 = prof.eta_range(1), prof.eta_range(2)
    assert 30 / 16 / LAM <= r1.lower <= 1900.0 and r1.contains(1900.0)
    assert 1 / 16 / LAM <= r2.lower <= 450.0 and r2.contains(450.0)
    assert not r2.contains(225.0) and not r1.contains(1.0)
    for E in (PowerEndPenalty(1900.0, 1), PowerEndPenalty(450.0, 2)):
        assert prof.satisfies(E)


def test_lemma_5_1_superposition_along_the_path():
    prof = car_example_profile()
    E1 = PowerEndPenalty(prof.eta_range(1).lower * (1 + 1e-9), 1)
    E2 = PowerEndPenalty(prof.eta_range(2).lower * (1 + 1e-9), 2)
    for w in ([0.5, 0.5], [0.3, 0.9], [2.0, 0.0]):
        assert prof.satisfies(SumOfEndPenalties([E1, E2], w))
    # The weight condition matters: 0.9 E1 fails where E1's bound binds.
    assert not prof.satisfies(SumOfEndPenalties([E1], [0.9]))


def test_constant_positive_v_makes_the_quadratic_penalty_inadmissible():
    """v > 0 keeps F(p(0), 0, u_P, v) > 0 at θ = 0 where dE2/dθ = 0: no η works for k = 2."""
    path, law = car_path(), FirstOrderTimingLaw(LAM)
    F = car_stage_cost(path)
    assert not end_penalty_eta_range(2, path, law, F, v=0.5).feasible
    assert end_penalty_eta_range(1, path, law, F, v=0.5).feasible


# -- data of Figs. 5.3 and 5.4 ---------------------------------------------------------------

def test_fig_5_3_inputs_are_admissible_and_theta_decays():
    t = np.linspace(0, 5000, 501)
    d = car_fig_5_3_data(t)
    assert np.allclose(d.theta, -30 * np.exp(-LAM * t))
    lo, hi = CarModel().input_bounds.lower, CarModel().input_bounds.upper
    assert np.all(d.u >= lo) and np.all(d.u <= hi)  # "Clearly ... admissible inputs"
    # u2_P does not vanish at the end of the path (zoom of Fig. 5.3): it tends to ũ2.
    late = car_fig_5_3_data([2e4])
    assert late.u[0, 1] == pytest.approx(car_input_offset()[1], abs=5e-3)


def test_fig_5_4_rates():
    th, F, rates = car_fig_5_4_data(theta_grid=np.linspace(-30, 0, 301))
    g = -LAM * th
    assert np.allclose(rates[0], -1900 * g) and np.allclose(rates[1], 450 * th * g)
    assert np.all(F >= 0) and F[-1] < 1e-20 and rates.shape == (2, 301)
    prof = car_example_profile(theta_grid=th)
    assert np.allclose(F, prof.stage_cost)
    assert CAR_Q_HAT[3, 3] == 0.5 and CAR_R[2, 2] == 1.0
