"""RDE (3.21), ARE (3.22), K(t) (3.24) and V(t, e) (3.25) along the CSTR reference."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drake_mpfc.design.riccati import design_riccati, riccati_rhs, weight_matrix_Q
from drake_mpfc.thesis.cstr import CSTR_Q_F, CSTR_R_F, cstr_reference

T_END = 18.0


@pytest.fixture(scope="module")
def reference():
    return cstr_reference()


@pytest.fixture(scope="module")
def design(reference):
    return design_riccati(reference, CSTR_Q_F, CSTR_R_F, dt=1e-2)


def _lyapunov_balance(design, t0, t1, e0, gain):
    """Integrate e' = (A + B K)e and J' = eᵀ Q~ e; return V(t1) - V(t0) and -J(t1)."""

    def rhs(t, z):
        e = z[:2]
        A, B = design.reference.jacobians(min(t, T_END))
        K = gain(B, design.P_at(t))
        return np.concatenate([(A + B @ K) @ e, [e @ design.Q_tilde @ e]])

    sol = solve_ivp(rhs, (t0, t1), np.concatenate([e0, [0.0]]), method="LSODA",
                    rtol=1e-12, atol=1e-15)
    assert sol.success
    e1 = sol.y[:2, -1]
    return design.V(t1, e1) - design.V(t0, e0), -sol.y[2, -1], design.V(t0, e0)


@pytest.mark.parametrize("t0, t1", [(0.0, 6.0), (5.0, 18.0), (16.5, 21.0)])
@pytest.mark.parametrize("e0", [(0.05, 0.5), (-0.1, 0.2)])
def test_lyapunov_decay_along_the_ltv_loop(design, t0, t1, e0):
    """(3.27) with (3.29): dV/dt = -eᵀ Q~ e along e' = (A + BK)e, also across t = T."""
    change, integral, v0 = _lyapunov_balance(design, t0, t1, np.array(e0), design.gain)
    assert change == pytest.approx(integral, rel=1e-7, abs=1e-9 * v0)
    assert change < 0


def test_the_plus_sign_of_section_3_5_5_breaks_the_decay(design):
    """Errata: K = -1/2 R⁻¹ Bᵀ(P + I) does not give (3.27); the (P - I) of (3.24) does."""

    def plus(B, P):
        return -0.5 * design.R_inv @ B.T @ (P + np.eye(2))

    change, integral, v0 = _lyapunov_balance(design, 0.0, 6.0, np.array([0.05, 0.5]), plus)
    assert abs(change - integral) > 1e-3 * v0


def test_terminal_condition_solves_the_are(design):
    A, B = design.A[-1], design.B[-1]
    P, Q = design.P_T, design.Q[-1]
    residual = P @ B @ design.R_inv @ B.T @ P - Q - P @ A - A.T @ P  # (3.22)
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(Q))
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert np.all(np.linalg.eigvals(A - B @ design.R_inv @ B.T @ P).real < 0)  # stabilising
    for t in (T_END, 25.0, 1e3):
        assert np.allclose(design.P_at(t), P, rtol=0, atol=1e-12)
        assert np.allclose(design.P_dot_at(t), 0.0, atol=1e-6)


def test_the_tabulated_solution_satisfies_the_rde(design):
    """P on the grid and between its nodes against the right-hand side of (3.21)."""
    t = np.linspace(0.013, 17.987, 97)  # off the grid
    A, B = design.reference.jacobians(t)
    Q = weight_matrix_Q(A, B, design.Q_tilde, design.R_inv)
    rhs = riccati_rhs(design.P_at(t), A, B, Q, design.R_inv)
    scale = np.max(np.abs(design.P_dot))
    assert np.max(np.abs(design.P_dot_at(t) - rhs)) < 1e-5 * scale
    # centred differences of the tabulated P (independent of the interpolant)
    P, dt = design.P, np.diff(design.t)[0]
    fd = (P[2:] - P[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - design.P_dot[1:-1])) < 1e-3 * scale
    assert scale > 1e-2  # P really varies along the reference


def test_weights_and_gain_formulas(design):
    t = np.array([0.0, 3.21, 9.87, 17.0])
    A, B = design.reference.jacobians(t)
    Q = design.Q_tilde + A + np.swapaxes(A, 1, 2) + B @ np.swapaxes(B, 1, 2) / 1e-3
    assert np.allclose(design.Q_at(t), Q)
    assert np.all(np.linalg.eigvalsh(design.Q) > 0)  # (3.29) holds on the grid
    P = design.P_at(t)
    K = -0.5 / 1e-3 * np.swapaxes(B, 1, 2) @ (P - np.eye(2))  # (3.24)
    assert np.allclose(design.K_at(t), K, rtol=1e-12)
    assert np.allclose(design.K_at(design.t), design.K, rtol=1e-10)
    assert np.allclose(design.closed_loop_matrix(t), A + B @ K)


def test_V_is_a_quadratic_form_bounded_below_by_the_norm(design):
    rng = np.random.default_rng(3)
    e = rng.normal(size=(50, 2))
    t = rng.uniform(0, 25, size=50)
    V = design.V(t, e)
    assert np.allclose(V, np.einsum("ki,kij,kj->k", e, design.P_at(t) + np.eye(2), e))
    assert np.all(V >= np.sum(e**2, axis=1))  # P(t) >= 0 (Lemma 3.1), (3.28a) with c1 = 1


def test_grid_resolution_does_not_change_P(reference, design):
    fine = design_riccati(reference, CSTR_Q_F, CSTR_R_F, dt=1e-3)
    assert fine.t.size == 18001 and np.isclose(fine.t[1] - fine.t[0], 1e-3)
    assert np.allclose(fine.P[::10], design.P, rtol=1e-8)


def test_too_small_Q_tilde_is_reported_with_the_needed_size(reference):
    small = 0.1 * np.eye(2)
    with pytest.raises(ValueError, match="Q~ must be larger") as err:
        design_riccati(reference, small, CSTR_R_F, dt=0.1)
    shift = float(str(err.value).rsplit("a > ", 1)[1])
    design_riccati(reference, small + 1.01 * shift * np.eye(2), CSTR_R_F, dt=0.1)


@pytest.mark.parametrize("Q_tilde, R", [
    (np.array([[1.0, 2.0], [0.0, 1.0]]), CSTR_R_F),  # not symmetric
    (np.diag([1.0, -1.0]), CSTR_R_F),  # not definite
    (np.eye(3), CSTR_R_F),  # wrong size
    (CSTR_Q_F, np.array([[0.0]])),
])
def test_bad_weights_raise(reference, Q_tilde, R):
    with pytest.raises(ValueError):
        design_riccati(reference, Q_tilde, R)


def test_negative_times_raise(design):
    with pytest.raises(ValueError, match="t >= 0"):
        design.P_at(-0.1)
