"""Time-varying LQ design along a reference: RDE (3.21), K(t) (3.24), V(t, e) (3.25).

Along x_r(t), u_r(t) the error e = x - x_r has the linearisation e' = A(t)e + B(t)w
(3.18). With a constant R > 0 and Q(t) = Q~ + A + Aᵀ + B R⁻¹ Bᵀ (3.29), the RDE

    P' = P B R⁻¹ Bᵀ P - Q - P A - Aᵀ P,   P(T) = P_T                          (3.21)

with P_T the stabilising solution of the ARE at t = T (3.22) gives the feedback

    K(t) = -1/2 R⁻¹ Bᵀ(t) (P(t) - I)                                          (3.24)

under which V(t, e) = eᵀ(P(t) + I)e (3.25) decays as V' = -eᵀ Q~ e, by (3.27). The
text of Section 3.5.5 writes K with (P + I); only (3.24)'s (P - I) makes (3.27) hold
(docs/thesis_examples.md, erratum ER1). For t >= T everything is constant: P(t) = P_T.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline
from scipy.linalg import solve_continuous_are

from drake_mpfc.bounds import check_spd
from drake_mpfc.design.reference import Reference

__all__ = ["RiccatiDesign", "design_riccati", "weight_matrix_Q", "riccati_rhs", "time_grid"]


def time_grid(T: float, dt: float) -> np.ndarray:
    """Uniform grid on [0, T] with step <= dt (T/dt rounded up to whole steps)."""
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    steps = max(1, int(np.ceil(T / dt - 1e-9)))
    return np.linspace(0.0, T, steps + 1)


def weight_matrix_Q(A, B, Q_tilde, R_inv) -> np.ndarray:
    """Q(t) = Q~ + A + Aᵀ + B R⁻¹ Bᵀ (3.29), vectorised over leading axes."""
    return Q_tilde + A + np.swapaxes(A, -1, -2) + B @ R_inv @ np.swapaxes(B, -1, -2)


def riccati_rhs(P, A, B, Q, R_inv) -> np.ndarray:
    """P' of the RDE (3.21), vectorised over leading axes."""
    At = np.swapaxes(A, -1, -2)
    PB = P @ B
    return PB @ R_inv @ np.swapaxes(PB, -1, -2) - Q - P @ A - At @ P


@dataclass(frozen=True, eq=False)
class RiccatiDesign:
    """P(t), K(t), Q(t) of (3.21)-(3.29) on a grid t_0 = 0 < ... < t_N = T, and as
    functions of t >= 0 (P by cubic Hermite interpolation with the exact P' of (3.21);
    constant for t >= T)."""

    reference: Reference
    Q_tilde: np.ndarray
    R: np.ndarray
    t: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    P: np.ndarray
    P_dot: np.ndarray
    K: np.ndarray
    ode_evaluations: int = 0
    _spline: CubicHermiteSpline = field(default=None, repr=False)

    @property
    def T(self) -> float:
        return float(self.t[-1])

    @property
    def nx(self) -> int:
        return self.P.shape[-1]

    @property
    def P_T(self) -> np.ndarray:
        """Solution of the ARE (3.22) at t = T."""
        return self.P[-1]

    @property
    def R_inv(self) -> np.ndarray:
        return np.linalg.inv(self.R)

    def _times(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if np.any(t < 0) or not np.all(np.isfinite(t)):
            raise ValueError("the design is defined for finite t >= 0")
        return np.minimum(t, self.T)

    def P_at(self, t) -> np.ndarray:
        """P(t), shape (*t.shape, nx, nx)."""
        t = self._times(t)
        P = self._spline(t).reshape(t.shape + (self.nx, self.nx))
        return 0.5 * (P + np.swapaxes(P, -1, -2))

    def P_dot_at(self, t) -> np.ndarray:
        """P'(t) (zero for t > T)."""
        t = np.asarray(t, dtype=float)
        dP = self._spline(self._times(t), 1).reshape(t.shape + (self.nx, self.nx))
        dP = np.where((t > self.T)[..., None, None], 0.0, dP)
        return 0.5 * (dP + np.swapaxes(dP, -1, -2))

    def shape_matrix(self, t) -> np.ndarray:
        """P(t) + I, the matrix of V and of the level-set ellipsoids."""
        return self.P_at(t) + np.eye(self.nx)

    def A_at(self, t) -> np.ndarray:
        return self.reference.jacobians(self._times(t))[0]

    def B_at(self, t) -> np.ndarray:
        return self.reference.jacobians(self._times(t))[1]

    def Q_at(self, t) -> np.ndarray:
        A, B = self.reference.jacobians(self._times(t))
        return weight_matrix_Q(A, B, self.Q_tilde, self.R_inv)

    def K_at(self, t) -> np.ndarray:
        """K(t) = -1/2 R⁻¹ Bᵀ(t) (P(t) - I) (3.24), shape (*t.shape, nu, nx)."""
        return self.gain(self.B_at(t), self.P_at(t))

    def gain(self, B, P) -> np.ndarray:
        """(3.24) for given B, P (errata: P - I, not P + I)."""
        return -0.5 * self.R_inv @ np.swapaxes(B, -1, -2) @ (P - np.eye(self.nx))

    def closed_loop_matrix(self, t) -> np.ndarray:
        """A(t) + B(t) K(t), the LTV closed loop of (3.18) under (3.24)."""
        A, B = self.reference.jacobians(self._times(t))
        return A + B @ self.gain(B, self.P_at(t))

    def V(self, t, e) -> np.ndarray:
        """V(t, e) = eᵀ(P(t) + I)e (3.25), broadcast over t.shape and e's leading axes."""
        e = np.asarray(e, dtype=float)
        M = self.shape_matrix(t)
        return np.einsum("...i,...ij,...j->...", e, M, e)


def design_riccati(reference: Reference, Q_tilde, R, dt: float = 1e-3,
                   rtol: float = 1e-12, atol: float | None = None) -> RiccatiDesign:
    """Solve (3.29), (3.22) and (3.21) along `reference` and tabulate P, K, Q on a grid.

    Q_tilde (Q~ > 0) and R > 0 are constant weights (Assumption 3.4). Raises ValueError if
    Q(t) of (3.29) is not positive definite on the grid, saying by how much Q~ must grow,
    or if (A(T), B(T)) is not stabilisable (no stabilising ARE solution).

    The RDE is integrated backwards from T over the symmetric part only (the full matrix
    equation has an unstable antisymmetric mode) with the implicit Radau method: the
    linearisation of (3.21) contains A - B R⁻¹ Bᵀ P, whose fast eigenvalue for a small R
    (about -4400/min for the CSTR) makes the RDE stiff.
    """
    model = reference.model
    nx, nu = model.nx, model.nu
    Q_tilde = check_spd(Q_tilde, "Q_tilde", nx)
    R = check_spd(R, "R", nu)
    R_inv = np.linalg.inv(R)
    t = time_grid(reference.T, dt)
    A, B = reference.jacobians(t)
    Q = weight_matrix_Q(A, B, Q_tilde, R_inv)
    lam = np.linalg.eigvalsh(Q)[:, 0]
    if np.any(lam <= 0):
        k = int(np.argmin(lam))
        raise ValueError(
            f"Q(t) = Q~ + A + Aᵀ + B R⁻¹ Bᵀ of (3.29) is not positive definite: smallest "
            f"eigenvalue {lam[k]:.4g} at t = {t[k]:.4g}; Q~ must be larger, e.g. Q~ + a I "
            f"with a > {-lam.min():.4g}")
    try:
        P_T = solve_continuous_are(A[-1], B[-1], Q[-1], R)  # (3.22)
    except (ValueError, np.linalg.LinAlgError) as err:
        raise ValueError(f"no stabilising solution of the ARE (3.22) at t = T: "
                         f"(A(T), B(T)) not stabilisable? ({err})") from err
    P_T = 0.5 * (P_T + P_T.T)
    scale = max(1.0, float(np.max(np.abs(P_T))))
    atol = rtol * scale if atol is None else float(atol)

    upper = np.triu_indices(nx)

    def unpack(p):
        P = np.zeros(p.shape[1:] + (nx, nx))
        P[..., upper[0], upper[1]] = np.moveaxis(p, 0, -1)
        return P + np.swapaxes(np.triu(P, 1), -1, -2)

    def rhs(s, p):
        As, Bs = reference.jacobians(s)
        P = unpack(p[:, None])[0]
        return riccati_rhs(P, As, Bs, weight_matrix_Q(As, Bs, Q_tilde, R_inv), R_inv)[upper]

    sol = solve_ivp(rhs, (t[-1], t[0]), P_T[upper], method="Radau", t_eval=t[::-1],
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise ValueError(f"the RDE (3.21) could not be integrated: {sol.message}")
    P = unpack(sol.y[:, ::-1])
    P[-1] = P_T
    if np.linalg.eigvalsh(P + np.eye(nx))[:, 0].min() <= 0:
        raise ValueError("P(t) + I is not positive definite along the RDE solution")
    P_dot = riccati_rhs(P, A, B, Q, R_inv)
    K = -0.5 * R_inv @ np.swapaxes(B, -1, -2) @ (P - np.eye(nx))  # (3.24)
    spline = CubicHermiteSpline(t, P.reshape(-1, nx * nx), P_dot.reshape(-1, nx * nx))
    return RiccatiDesign(reference, Q_tilde, R, t, A, B, Q, P, P_dot, K, sol.nfev, spline)
