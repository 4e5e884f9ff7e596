"""The bounds of Appendix F, Step 3, for a fully actuated robot, and the level c of (F.9).

`robot_bounds` computes B̄, C̄, ḡ, p̄', p̄'' and the radius of (F.8) (`RobotBounds`) by sampled
maximisation with local refinement (see `drake_mpfc.design.terminal_regions`);
`level_set_radius` is the largest c of (F.9). `check_robot_model` checks the robot model
interface B(q) q'' + C(q, q') q' + g(q) = u the bounds need.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from drake_mpfc.bounds import check_spd
from drake_mpfc.design.path_parameter_region import PathParameterRegion
from drake_mpfc.paths import Path

__all__ = ["RobotBounds", "robot_bounds", "level_set_radius", "check_robot_model"]


@dataclass(frozen=True)
class RobotBounds:
    """The bounds of Appendix F, Step 3, and the radius of (F.8).

    p_ddot_bar is the supremum over E_z of ||p̈|| = ||p_θθ θ'^2 + p_θ K_η η||. The estimate
    of Appendix F, ||p_θθ||max θ'_max^2 + ||p_θ||max |k1 θ0 + k2 θ'_max|, is not an upper
    bound: |k1 θ0 + k2 θ'_max| is |v_E| at the corner (θ0, θ'_max) (0.002 for k2 = -1.33,
    0 for -1.325), while |v_E| reaches 0.53 at (θ0, 0). `thesis_p_ddot_estimate` keeps it
    for comparison.
    """

    torque_limit: float
    """ū of (F.7a): the largest 2-norm ball inside the input box [N m]."""
    joint_speed_limit: float
    """q̄' of (F.7b): the largest 2-norm ball inside the joint-speed box [rad/s]."""
    B_bar: float
    """max over q of ||B(q)||_2."""
    C_bar: float
    """max over q and ||q'|| <= q̄' of ||C(q, q')||_2 (so ||C q'|| <= C̄ q̄')."""
    g_bar: float
    """max over q of ||g(q)||_2."""
    p_dot_bar: float
    """max over E_z of ||ṗ|| = ||p_θ(θ) θ'||."""
    p_ddot_bar: float
    """max over E_z of ||p̈|| = ||p_θθ(θ) θ'^2 + p_θ(θ) v_E(z)||."""
    K_xi_norm: float
    """||K_ξ||_2."""
    error_radius: float
    """The right side of (F.8): ||ξ|| below it keeps ||u_E|| <= ū."""
    thesis_p_ddot_estimate: float
    """||p_θθ||max θ'_max^2 + ||p_θ||max |k1 θ0 + k2 θ'_max|, as printed in Appendix F."""


def robot_bounds(model, path: Path, z_region: PathParameterRegion, K_xi, *,
                 torque_limit: float | None = None, joint_speed_limit: float | None = None,
                 grid_points: int = 73, max_grid_points: int = 1_000_000) -> RobotBounds:
    """B̄, C̄, ḡ, p̄', p̄'' and the radius of (F.8) for a fully actuated robot.

    Limits default to the largest 2-norm balls inside the model's input and joint-speed
    boxes (F.7). Maxima are sampled on grids of ``grid_points`` per angle (at most
    ``max_grid_points`` in all) and refined by pattern search; see the module docstring of
    `drake_mpfc.design.terminal_regions`.
    """
    n = check_robot_model(model, path)
    K_xi = np.asarray(K_xi, dtype=float)
    if K_xi.shape != (n, 2 * n):
        raise ValueError(f"K_xi must have shape ({n}, {2 * n}), got {K_xi.shape}")
    u_bar = _ball_in_box(model.input_bounds, slice(None), torque_limit, "torque_limit")
    qd_bar = _ball_in_box(model.state_bounds, slice(n, 2 * n), joint_speed_limit,
                          "joint_speed_limit")
    grid_points = int(grid_points)
    if grid_points < 9:
        raise ValueError(f"grid_points must be >= 9, got {grid_points}")

    torus = (np.full(n, -np.pi), np.full(n, np.pi), np.ones(n, bool))

    def per_axis(d):
        return max(9, min(grid_points, int(max_grid_points ** (1.0 / d))))

    B_bar = _grid_maximum(lambda q: _spectral_norm(model.mass_matrix(q)), *torus, per_axis(n))
    g_bar = _grid_maximum(lambda q: np.linalg.norm(model.gravity(q), axis=-1), *torus,
                          per_axis(n))
    lo, hi, per = _sphere_box(n)
    C_unit = _grid_maximum(
        lambda w: _spectral_norm(model.coriolis(w[:, :n], _sphere(w[:, n:], n))),
        np.r_[torus[0], lo], np.r_[torus[1], hi], np.r_[torus[2], per], per_axis(2 * n - 1))
    C_bar = C_unit * qd_bar

    # ṗ and p̈ on E_z, parametrised by (η1, s) with θ' = s θ'_max(η1), s ∈ [0, 1].
    zr = z_region
    eta1_min = zr.theta0 - zr.theta_end

    def along(w):
        eta1, eta2 = w[:, 0], w[:, 1] * zr.eta2_max(w[:, 0])
        d = path.derivatives(eta1 + zr.theta_end, 2)
        v = eta1 * zr.K_eta[0] + eta2 * zr.K_eta[1]
        return d, eta2, v

    def p_dot(w):
        d, eta2, _ = along(w)
        return np.linalg.norm(d[1], axis=-1) * eta2

    def p_ddot(w):
        d, eta2, v = along(w)
        return np.linalg.norm(d[2] * eta2[:, None] ** 2 + d[1] * v[:, None], axis=-1)

    box = (np.array([eta1_min, 0.0]), np.array([0.0, 1.0]), np.zeros(2, bool))
    p_dot_bar = _grid_maximum(p_dot, *box, (1001, 101))
    p_ddot_bar = _grid_maximum(p_ddot, *box, (1001, 101))
    d = path.derivatives(np.linspace(zr.theta0, zr.theta_end, 4001), 2)
    thesis_p_ddot = (np.linalg.norm(d[2], axis=-1).max() * zr.theta_dot_max ** 2
                     + np.linalg.norm(d[1], axis=-1).max()
                     * abs(zr.K_eta[0] * eta1_min + zr.K_eta[1] * zr.theta_dot_max))

    K_norm = float(np.linalg.norm(K_xi, 2))
    margin = u_bar - C_bar * qd_bar - g_bar - B_bar * p_ddot_bar
    return RobotBounds(u_bar, qd_bar, B_bar, C_bar, g_bar, p_dot_bar, p_ddot_bar, K_norm,
                       margin / (B_bar * K_norm), float(thesis_p_ddot))


def level_set_radius(P_xi, bounds: RobotBounds) -> float:
    """The largest c of (F.9): on ξ^T P_ξ ξ <= c^2, ||ξ|| <= (F.8) and ||ξ2|| <= q̄' - p̄'.

    max ||ξ|| on the ellipsoid is c / sqrt(λmin(P_ξ)) and max ||ξ2|| is
    c sqrt(λmax([P_ξ^-1]_22)); c is the smaller of the two limits.
    """
    P = check_spd(P_xi, "P_xi", np.shape(P_xi)[0])
    n = P.shape[0] // 2
    if P.shape[0] != 2 * n:
        raise ValueError(f"P_xi must be (2n, 2n), got {P.shape}")
    speed_room = bounds.joint_speed_limit - bounds.p_dot_bar
    if not bounds.error_radius > 0:
        raise ValueError(
            f"(F.9b) has no solution: u_bar - C_bar q'_bar - g_bar - B_bar p''_bar = "
            f"{bounds.error_radius * bounds.B_bar * bounds.K_xi_norm:.4g} N m <= 0 "
            f"(u_bar = {bounds.torque_limit}, C_bar q'_bar = "
            f"{bounds.C_bar * bounds.joint_speed_limit:.4g}, g_bar = {bounds.g_bar:.4g}, "
            f"B_bar p''_bar = {bounds.B_bar * bounds.p_ddot_bar:.4g})")
    if not speed_room > 0:
        raise ValueError(f"(F.9c) has no solution: q'_bar = {bounds.joint_speed_limit} <= "
                         f"p'_bar = {bounds.p_dot_bar:.4g}; lower theta_dot_max")
    c_input = bounds.error_radius * np.sqrt(np.linalg.eigvalsh(P)[0])
    c_speed = speed_room / np.sqrt(np.linalg.eigvalsh(np.linalg.inv(P)[n:, n:])[-1])
    return float(min(c_input, c_speed))


def check_robot_model(model, path) -> int:
    """The number of joints n of a robot model with the interface of Appendix F (module
    docstring of `drake_mpfc.design.terminal_regions`) and a joint-space path of dim n."""
    def need(*names):
        for name in names:
            if not hasattr(model, name):
                raise TypeError(f"model must be a robot model B q'' + C q' + g = u with "
                                f"{name!r}, got {type(model).__name__}")

    need("nx", "nu")
    n = int(model.nu)
    if n < 1 or int(model.nx) != 2 * n:
        raise ValueError(f"Appendix F needs a fully actuated robot, x = (q, q') with one input "
                         f"per joint (nx = 2 nu); got nx = {model.nx}, nu = {model.nu}")
    need("mass_matrix", "coriolis", "gravity", "input_bounds", "state_bounds")
    if not isinstance(path, Path):
        raise TypeError(f"path must be a drake_mpfc.paths.Path, got {type(path).__name__}")
    if path.dim != n:
        raise ValueError(f"the path must be in joint space (dim {n}), got dim {path.dim}")
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-np.pi, np.pi, (3, n)), rng.uniform(-1.0, 1.0, (3, n))
    shapes = {"mass_matrix(q)": (np.shape(model.mass_matrix(q)), (3, n, n)),
              "coriolis(q, qd)": (np.shape(model.coriolis(q, qd)), (3, n, n)),
              "gravity(q)": (np.shape(model.gravity(q)), (3, n))}
    for name, (got, want) in shapes.items():
        if got != want:
            raise ValueError(f"model.{name} must be vectorised with shape (..., {want[1:]}), "
                             f"got {got} for 3 points")
    if not np.allclose(model.coriolis(q, 2.0 * qd), 2.0 * model.coriolis(q, qd),
                       rtol=1e-9, atol=1e-12):
        raise ValueError("model.coriolis(q, qd) must be linear in qd")
    return n


def _ball_in_box(box, index, value, name: str) -> float:
    if value is None:
        lower, upper = box.lower[index], box.upper[index]
        value = float(np.min(np.minimum(-lower, upper)))
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and positive (a bounded box around 0), "
                         f"got {value}")
    return value


def _spectral_norm(M) -> np.ndarray:
    """||M||_2 over leading axes: sqrt(λmax(M^T M))."""
    M = np.asarray(M, dtype=float)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(np.swapaxes(M, -1, -2) @ M)[..., -1], 0.0))


def _sphere_box(n: int):
    """Box and periodicity of the hyperspherical angles of S^(n-1) (none for n = 1)."""
    if n == 1:
        return np.zeros(0), np.zeros(0), np.zeros(0, bool)
    lo = np.zeros(n - 1)
    hi = np.r_[np.full(n - 2, np.pi), 2.0 * np.pi]
    return lo, hi, np.r_[np.zeros(n - 2, bool), True]


def _sphere(phi, n: int) -> np.ndarray:
    """Unit vectors of R^n from hyperspherical angles phi (..., n-1)."""
    if n == 1:
        return np.ones(phi.shape[:-1] + (1,))
    s = np.cumprod(np.concatenate([np.ones(phi.shape[:-1] + (1,)), np.sin(phi)], -1), -1)
    c = np.concatenate([np.cos(phi), np.ones(phi.shape[:-1] + (1,))], -1)
    return s * c


def _grid_maximum(fun, lower, upper, periodic, num, keep: int = 8, rounds: int = 48,
                  chunk: int = 200_000) -> float:
    """max of fun (vectorised over rows (m, d)) over a box: dense grid, then pattern search.

    The grid has num points per axis (periodic axes without the duplicate end point);
    each round evaluates the 5^d points at offsets {-1, -1/2, 0, 1/2, 1} h around the
    ``keep`` best points so far and halves h, which converges on the local maxima the
    grid resolved (to ~1e-14 of the period after 48 rounds).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    periodic = np.asarray(periodic, bool)
    d = lower.size
    nums = np.broadcast_to(np.asarray(num, int), (d,))
    axes = [np.linspace(lo, hi, k, endpoint=not per)
            for lo, hi, k, per in zip(lower, upper, nums, periodic)]
    h = np.array([(hi - lo) / (k if per else k - 1)
                  for lo, hi, k, per in zip(lower, upper, nums, periodic)])
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    values = np.concatenate([fun(grid[i:i + chunk]) for i in range(0, len(grid), chunk)])
    best = np.argsort(values)[-keep:]
    points, values = grid[best], values[best]
    offsets = np.array(list(itertools.product((-1.0, -0.5, 0.0, 0.5, 1.0), repeat=d)))
    span = upper - lower
    for _ in range(rounds):
        trial = (points[:, None, :] + offsets[None, :, :] * h).reshape(-1, d)
        trial = np.where(periodic, lower + np.mod(trial - lower, span),
                         np.clip(trial, lower, upper))
        trial = np.unique(np.concatenate([points, trial]), axis=0)
        vals = fun(trial)
        best = np.argsort(vals)[-keep:]
        points, values = trial[best], vals[best]
        h = 0.5 * h
    if not np.all(np.isfinite(values)):
        raise ValueError("a bound of Appendix F is not finite")
    return float(values.max())
