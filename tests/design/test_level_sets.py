"""LP (3.39) for π(t), shrinking (3.44) for π~(t), and their invariance for the CSTR.

Most tests use a grid of δt = 0.01 min; one designs on the thesis's grid δt = 1e-3 min
(18 001 nodes). The constraints are checked here
with formulas of their own: support functions through (P + I)⁻¹, generalized eigenvalues,
and V' = eᵀP'e + 2eᵀ(P + I)(f(x_r + e, u_r + K e) - x_r') with x_r' from the reference.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drake_mpfc.design.level_sets import (
    ShrinkingOptions,
    compare_with_constant_level,
    constructive_level,
    design_level_sets,
    ellipsoid_volume,
    largest_level_below,
    level_set_coefficients,
)
from drake_mpfc.thesis.cstr import cstr_riccati

T_END = 18.0


@pytest.fixture(scope="module")
def riccati():
    return cstr_riccati(dt=1e-2)


@pytest.fixture(scope="module")
def design(riccati):
    return design_level_sets(riccati)


# --------------------------------------------------------------------- independent checks
def lp_data(riccati):
    """q, support-function bounds of (3.39e-h) and the grid, computed without S."""
    M_inv = np.linalg.inv(riccati.P + np.eye(2))
    q = np.min(np.linalg.eigvals(M_inv @ riccati.Q_tilde).real, axis=1)  # (3.39d)
    sigma = np.sqrt(np.diagonal(M_inv, axis1=1, axis2=2))  # max e_i over {eᵀMe <= 1}
    K = riccati.K[:, 0, :]
    kappa = np.sqrt(np.einsum("ki,kij,kj->k", K, M_inv, K))
    model = riccati.reference.model
    x_r, u_r = riccati.reference.state_and_input(riccati.t)
    margins = np.concatenate([x_r - model.state_bounds.lower, model.state_bounds.upper - x_r,
                              u_r - model.input_bounds.lower, model.input_bounds.upper - u_r], 1)
    norms = np.concatenate([sigma, sigma, kappa[:, None], kappa[:, None]], 1)
    return q, margins, norms


def lp_violation(riccati, pi):
    """Largest violation of (3.39c-h) (relative), (3.39d) at both ends of each interval."""
    q, margins, norms = lp_data(riccati)
    slope = np.diff(pi) / np.diff(riccati.t)
    decay = np.maximum(-q[:-1] * pi[:-1] - 2 * slope, -q[1:] * pi[1:] - 2 * slope) / pi[1:]
    box = np.max(norms * pi[:, None] / margins - 1.0)
    return max(float(np.max(-pi)), float(np.max(decay)), float(box))


def lp_optimum(riccati):
    """The greatest feasible point of the discretised (3.39), by a plain backward loop."""
    q, margins, norms = lp_data(riccati)
    bound = np.min(margins / norms, axis=1)
    dt = np.diff(riccati.t)
    pi = bound.copy()
    for k in range(pi.size - 2, -1, -1):
        pi[k] = min(bound[k], pi[k + 1] / (1 - 0.5 * q[k] * dt[k]),
                    pi[k + 1] * (1 + 0.5 * q[k + 1] * dt[k]))
    return pi


def v_dot(riccati, k, e):
    """V'(t_k, e) along the nonlinear error dynamics (3.13) under u = K e + u_r."""
    ref = riccati.reference
    t = riccati.t[k]
    x_r, u_r = ref.state_and_input(t)
    x_dot = ref.state_derivative(t)
    K, M, P_dot = riccati.K[k], riccati.P[k] + np.eye(2), riccati.P_dot[k]
    if np.ndim(k):
        x_r, u_r, x_dot, K, M, P_dot = (a[:, None] for a in (x_r, u_r, x_dot, K, M, P_dot))
    u = u_r + np.einsum("...ij,...j->...i", K, e)
    f = ref.model.f(x_r + e, u) - x_dot
    return (np.einsum("...i,...ij,...j->...", e, P_dot, e)
            + 2 * np.einsum("...i,...ij,...j->...", e, M, f))


def boundary_points(riccati, k, level, count=2000, radii=None):
    """e = level L⁻ᵀ ξ (M = L Lᵀ): the ellipsoid boundary (or interior with radii)."""
    angle = np.linspace(0, 2 * np.pi, count, endpoint=False)
    xi = np.stack([np.cos(angle), np.sin(angle)], -1)
    if radii is not None:
        xi = (radii[:, None, None] * xi[None]).reshape(-1, 2)
    L = np.linalg.cholesky(riccati.P[k] + np.eye(2))
    Lt_inv = np.linalg.inv(np.swapaxes(L, -1, -2))
    return np.asarray(level)[..., None, None] * np.einsum("...ij,sj->...si", Lt_inv, xi)


# ------------------------------------------------------------------------------ LP (3.39)
def test_lp_solution_meets_every_constraint(riccati, design):
    assert np.all(design.pi > 0)
    assert lp_violation(riccati, design.pi) <= 1e-12
    assert design.lp_info["raw_violation"] < 1e-7  # Clarabel's own point, before clean-up


def test_lp_solution_is_the_optimum(riccati, design):
    """The feasible set is a lattice; its greatest element is the LP's optimum."""
    best = lp_optimum(riccati)
    assert np.allclose(design.pi, best, rtol=1e-7)
    weights = np.diff(riccati.t)
    integral = np.sum(0.5 * weights * (best[1:] + best[:-1]))
    assert design.lp_info["objective"] == pytest.approx(integral, rel=1e-8)


def test_lemma_3_3_level_is_feasible(riccati, design):
    pi = constructive_level(riccati)
    assert np.all(pi > 0) and np.all(np.diff(pi) >= 0)
    assert pi[-1] == pytest.approx(2 * pi[0])
    assert lp_violation(riccati, pi) <= 1e-12
    assert np.all(pi <= design.pi * (1 + 1e-9))  # dominated by the optimum


def test_largest_level_below_is_a_backward_min():
    rng = np.random.default_rng(0)
    cap, log_c = rng.uniform(0.5, 2.0, 50), rng.normal(0.0, 0.1, 49)
    pi = largest_level_below(cap, log_c)
    assert np.all(pi <= cap * (1 + 1e-14))
    assert np.all(pi[:-1] <= np.exp(log_c) * pi[1:] * (1 + 1e-14))
    # every node is tight on one of its constraints
    tight = np.isclose(pi, cap) | np.r_[np.isclose(pi[:-1], np.exp(log_c) * pi[1:]), False]
    assert np.all(tight)


# -------------------------------------------------------------- invariance, LTV loop (3.18)
def _simulate(riccati, t0, e0, t1, nonlinear):
    ref = riccati.reference

    def rhs(t, e):
        x_r, u_r = ref.state_and_input(t)
        K = riccati.K_at(t)
        if nonlinear:
            return ref.model.f(x_r + e, u_r + K @ e) - ref.state_derivative(t)
        return riccati.closed_loop_matrix(t) @ e

    sol = solve_ivp(rhs, (t0, t1), e0, method="LSODA", rtol=1e-9, atol=1e-12,
                    dense_output=True)
    assert sol.success
    t = np.linspace(t0, t1, 801)
    return t, sol.sol(t).T


@pytest.mark.parametrize("t0", [0.0, 4.0, 7.9, 12.0, 17.0])
def test_ltv_level_set_is_positively_invariant(riccati, design, t0):
    for e0 in boundary_points(riccati, int(round(t0 / 0.01)), design.pi_at(t0), count=6):
        t, e = _simulate(riccati, t0, e0, t0 + 4.0, nonlinear=False)
        assert np.all(riccati.V(t, e) <= design.pi_at(t) ** 2 * (1 + 1e-6))


def test_decay_constraint_is_sharp_where_it_binds(riccati, design):
    """A notch in the bounds forces π down at the fastest rate (3.39d) allows; a solution
    started on the boundary in the slowest-decaying direction stays inside, grazing it."""
    coef = level_set_coefficients(riccati)
    k_notch = int(round(9.0 / 0.01))
    cap = coef.bound.copy()
    cap[k_notch] *= 0.3
    pi = largest_level_below(cap, coef.log_growth())
    k0 = k_notch - 150
    assert lp_violation(riccati, pi) <= 1e-12 and pi[k0] > 1.5 * pi[k_notch]
    M = riccati.P[k0] + np.eye(2)
    w, U = np.linalg.eig(np.linalg.solve(M, riccati.Q_tilde))  # slowest decay direction
    v = U[:, np.argmin(w.real)].real
    e0 = pi[k0] * v / np.sqrt(v @ M @ v)
    t, e = _simulate(riccati, riccati.t[k0], e0, riccati.t[k_notch], nonlinear=False)
    ratio = riccati.V(t, e) / np.interp(t, riccati.t, pi) ** 2
    assert np.all(ratio <= 1 + 1e-6)
    # grazing: V/π² starts flat, while a level with slack would fall at a rate of order q
    initial_rate = (1.0 - ratio[1]) / (t[1] - t[0])
    assert initial_rate < 0.01 * coef.q[k0]


# ---------------------------------------------------------- shrinking (3.44), nonlinear loop
def test_pi_tilde_is_below_pi_and_constant_after_T(design):
    assert np.all(design.pi_tilde > 0)
    assert np.all(design.pi_tilde <= design.pi)
    assert np.all(design.pi_tilde_at([T_END, 20.0, 100.0]) == design.pi_tilde[-1])
    halvings = design.shrink_info["halvings"]
    assert design.pi_tilde[-1] == pytest.approx(design.pi[-1] / 2**halvings, rel=1e-14)
    assert design.shrink_info["residual"] < 1e-9
    M, level = design.terminal_region(5.0)
    assert np.allclose(M, design.riccati.shape_matrix(5.0)) and level == design.pi_tilde_at(5.0)


def test_terminal_level_meets_3_44b_and_halving_was_needed(riccati, design):
    """φ_T = V' + ε V <= 0 on the whole ellipsoid at π~(T), > 0 somewhere at 2 π~(T)."""
    N = riccati.t.size - 1
    radii = np.linspace(0.01, 1.0, 100)

    def phi_max(level):
        e = boundary_points(riccati, N, level, count=720, radii=radii)
        return np.max(v_dot(riccati, N, e) + design.epsilon * riccati.V(T_END, e))

    assert phi_max(design.pi_tilde[-1]) <= 1e-12
    if design.shrink_info["halvings"]:
        assert phi_max(2 * design.pi_tilde[-1]) > 0
    q_T = np.min(np.linalg.eigvals(np.linalg.solve(riccati.P_T + np.eye(2),
                                                   riccati.Q_tilde)).real)
    assert design.epsilon == pytest.approx(0.5 * q_T)


def test_pi_tilde_meets_3_44d_on_dense_boundaries(riccati, design):
    """V'(t, e) <= 2 π~ π~' on ∂L~_t at both ends of every interval (Lemma C.3)."""
    k = np.arange(riccati.t.size)
    e = boundary_points(riccati, k, design.pi_tilde, count=1000)
    worst = np.max(v_dot(riccati, k, e), axis=1)
    slope = np.diff(design.pi_tilde) / np.diff(riccati.t)
    allowed_left = 2 * design.pi_tilde[:-1] * slope
    allowed_right = 2 * design.pi_tilde[1:] * slope
    scale = design.pi_tilde[1:] ** 2
    assert np.all(worst[:-1] - allowed_left <= 1e-9 * scale)
    assert np.all(worst[1:] - allowed_right <= 1e-9 * scale)
    # the shrinking is tight: at every node one of the two conditions, or π~ <= π, is
    # active, up to the sampling error of 1000 angles (about 1e-4 relative)
    active = ((worst[:-1] - allowed_left > -2e-4 * scale)
              | (worst[1:] - allowed_right > -2e-4 * scale)
              | np.isclose(design.pi_tilde[:-1], design.pi[:-1]))
    assert np.all(active)


@pytest.mark.parametrize("t0", [0.0, 4.0, 5.0, 10.0, 17.0])
def test_nonlinear_loop_stays_in_the_shrunken_level_set(riccati, design, t0):
    """(3.40) under u = K(t)e + u_r from ∂L~_t0: inside L~_t (for 5 min or up to T), and
    the constraints hold."""
    model = riccati.reference.model
    for e0 in boundary_points(riccati, int(round(t0 / 0.01)), design.pi_tilde_at(t0), count=6):
        t, e = _simulate(riccati, t0, e0, min(t0 + 5.0, T_END), nonlinear=True)
        assert np.all(riccati.V(t, e) <= design.pi_tilde_at(t) ** 2 * (1 + 1e-4))
        x_r, u_r = riccati.reference.state_and_input(t)
        u = u_r + np.einsum("kij,kj->ki", riccati.K_at(t), e)
        assert np.all(model.state_bounds.violation(x_r + e) == 0)
        assert np.all(model.input_bounds.violation(u) == 0)


def test_nonlinear_loop_decays_after_T(riccati, design):
    """For t >= T, V(t, e) <= V(T, e_T) exp(-ε (t - T)) on L~_T (Lemma 3.4, (3.44a-b))."""
    N = riccati.t.size - 1
    for e0 in boundary_points(riccati, N, design.pi_tilde[-1], count=6):
        t, e = _simulate(riccati, T_END, e0, T_END + 8.0, nonlinear=True)
        V = riccati.V(t, e)
        assert np.all(np.diff(V) < 0)
        assert np.all(V <= V[0] * np.exp(-design.epsilon * (t - T_END)) * (1 + 1e-6))


# -------------------------------------------------------------------- measurement of the gain
def test_time_varying_regions_are_larger_than_a_constant_level(riccati, design):
    comparison = compare_with_constant_level(design)
    c = comparison.c
    assert 0 < c <= design.pi_tilde.min() * (1 + 1e-12)  # the bound of Section 3.5.5
    assert np.all(comparison.volume_time_varying >= comparison.volume_constant * (1 - 1e-12))
    assert comparison.mean_ratio > 1.5
    # the constant level is itself invariant for (3.40) and inside the constraints
    k = np.arange(riccati.t.size - 1)
    e = boundary_points(riccati, k, np.full(k.size, c), count=500)
    assert np.max(v_dot(riccati, k, e)) <= 1e-12
    q, margins, norms = lp_data(riccati)
    assert np.all(norms * c <= margins)


def test_ellipsoid_volume():
    assert ellipsoid_volume(np.diag([4.0, 9.0]), 3.0) == pytest.approx(np.pi * 9 / 6)
    assert ellipsoid_volume(np.eye(3), 2.0) == pytest.approx(4 / 3 * np.pi * 8)
    rng = np.random.default_rng(1)
    M = np.array([[13.0, 0.5], [0.5, 2.0]])
    pts = rng.uniform(-1, 1, size=(200000, 2))
    inside = np.einsum("ki,ij,kj->k", pts, M, pts) <= 0.8**2
    assert ellipsoid_volume(M, 0.8) == pytest.approx(4 * inside.mean(), rel=0.02)


def test_options_are_validated():
    with pytest.raises(ValueError, match="decay_fraction"):
        ShrinkingOptions(decay_fraction=1.0)
    with pytest.raises(ValueError):
        ShrinkingOptions(directions=4)


def test_design_on_the_thesis_grid(design):
    """δt = 1e-3 min, 18 001 nodes: the LP (one sparse program for Clarabel) is optimal and
    feasible, and the whole design agrees with the coarse one (the grid is resolved)."""
    fine = design_level_sets(cstr_riccati(dt=1e-3))
    assert fine.t.size == 18001 and fine.lp_info["rows"] >= 6 * 18001
    assert "SolutionFound" in fine.lp_info["status"]
    assert lp_violation(fine.riccati, fine.pi) <= 1e-12
    assert np.allclose(fine.pi, lp_optimum(fine.riccati), rtol=1e-7)
    assert np.all(fine.pi_tilde <= fine.pi) and fine.shrink_info["residual"] < 1e-9
    t = np.linspace(0.0, T_END, 37)
    assert np.allclose(fine.pi_at(t), design.pi_at(t), rtol=1e-6)
    assert np.allclose(fine.pi_tilde_at(t), design.pi_tilde_at(t), rtol=1e-3)
