"""An independent CasADi + Ipopt implementation of the robot's output-MPFC OCP (5.19).

The discretised OCP of Section 5.2.2, written directly with `casadi.Opti` (not derived
from the package's OCP object), for checking our SQP's optimum and comparing compute
times. Augmented state xa = (q1, q2, q1', q2', θ, θ'), input ua = (u1, u2, v):

    min   sum_{k=0}^{N-1} h_k r_k^T W r_k
    s.t.  xa_0 = measured state (angles on the path's 2π-branch)
          xa_{k+1} = RK4(xa_k, ua_k, h_k)     one classical step, ua held    (5.21), (5.24b)
          |u_i,k| <= 4000, v_k in [-50, 50],  k = 0..N-1                      (5.22a)
          |q_i,k'| <= 1.5π,  k = 1..N                                         (5.22b)
          θ_k in [-5.3, 0], θ_k' >= 0,  k = 1..N                              Z (4.13)
          ξ_N^T P_ξ ξ_N <= c^2,  A_z z_N <= b_z                              (5.25)

with B(q) q'' + C(q, q') q' + g(q) = u (5.21a, consistent Coriolis matrix,
docs/thesis_examples.md erratum ER7 on (5.21e)), θ'' = v, h = T_p / N,
r = (e, e', θ, u - ũ, v), e = q - p(θ),
e' = q' - p'(θ) θ', ξ = (e, e'), p(θ) = (θ - π/3, 5 cos(0.6 (θ - π/3))) (5.23),
ũ = g(p(0)) (docs/thesis_examples.md erratum ER10: computed, not the printed numbers),
W = diag(Q, R), Q = diag(1e5, 1e5, 10, 10, 5), R = diag(1e-6, 1e-6, 1e-4).
All constraints are hard; there is no terminal cost. The interval lengths h_k are a parameter
(default T_p / N): our MPFC keeps its nodes fixed in time, so between two grid instants
the first interval is shorter.

`robot_problem()` builds the same problem on our side (`MPFCProblem`) for the tests and
benchmarks that compare the two.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel, TwoLinkArmParams
from drake_mpfc.problems import EllipsoidTerminalRegion, MPFCProblem
from drake_mpfc.scenarios.robot_mpfc import SCALE
from drake_mpfc.thesis.robot import (
    ROBOT_TERMINAL_RADIUS,
    URDF_G2,
    robot_path,
    robot_terminal_region,
)
from drake_mpfc.timing import IntegratorChainTimingLaw

Q_WEIGHTS = (1e5, 1e5, 10.0, 10.0, 5.0)
R_WEIGHTS = (1e-6, 1e-6, 1e-4)
X0 = np.array([-5.86, 2.43, 0.0, 0.0])
Z0 = np.array([-5.3, 0.0])
G2 = URDF_G2


@dataclass
class RobotProblem:
    """Our side of the comparison: the `MPFCProblem`, its terminal region and x(0), z(0)."""

    problem: MPFCProblem
    params: TwoLinkArmParams
    region: object
    x0: np.ndarray
    z0: np.ndarray

    def controller(self, options: SQPOptions | None = None, period: float = 0.005,
                   prepare: bool = True) -> MPFC:
        return MPFC(self.problem, period, options, prepare=prepare)


def robot_problem(intervals: int = 30, horizon: float = 0.75, region=None) -> RobotProblem:
    """Section 5.2.2's output MPFC on our OCP core (the problem of the Ipopt peer).

    ``region``: a terminal region to reuse (its computation takes about a second);
    default `robot_terminal_region` with the thesis's c = 1.59.
    """
    params = TwoLinkArmParams(g2=G2)
    model = TwoLinkArmModel(params)
    path = robot_path()
    if region is None:
        region = robot_terminal_region(model, path).with_radius(ROBOT_TERMINAL_RADIUS)
    pb = MPFCProblem(
        plant=model, path=path, timing=IntegratorChainTimingLaw(2),
        Q=np.diag(Q_WEIGHTS), R=np.diag(R_WEIGHTS), horizon=horizon, intervals=intervals,
        u_offset=model.gravity(path(0.0)), error_derivative=True, v_bounds=(-50.0, 50.0),
        terminal=EllipsoidTerminalRegion(region.P_xi, region.c, region.A_z, region.b_z),
        periodic_states=(0, 1), state_scale=SCALE[0], input_scale=SCALE[1],
        hard_state_bounds=True, hard_path_state_bounds=True)
    return RobotProblem(pb, params, region, X0.copy(), Z0.copy())


def _robot_dynamics(p: TwoLinkArmParams):
    """CasADi function f(xa, ua) of the augmented robot (5.21a) + θ'' = v."""
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 3)
    q, qd = x[0:2], x[2:4]
    c2 = ca.cos(q[1])
    B = ca.vertcat(ca.horzcat(p.b1 + p.b2 * c2, p.b3 + p.b4 * c2),
                   ca.horzcat(p.b3 + p.b4 * c2, p.b5))
    hc = p.c1 * ca.sin(q[1])
    C = ca.vertcat(ca.horzcat(hc * qd[1], hc * (qd[0] + qd[1])), ca.horzcat(-hc * qd[0], 0))
    g = ca.vertcat(p.g1 * ca.cos(q[0]) + p.g2 * ca.cos(q[0] + q[1]), p.g2 * ca.cos(q[0] + q[1]))
    qdd = ca.solve(B, u[0:2] - C @ qd - g)
    f = ca.Function("f", [x, u], [ca.vertcat(qd, qdd, x[5], u[2])])
    gravity = ca.Function("g", [x], [g])
    return f, gravity


def _rk4(f):
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 3)
    h = ca.SX.sym("h")
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return ca.Function("F", [x, u, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def _path_error():
    """ξ(xa) = (e, e') with p(θ) of (5.23) and p'(θ) by differentiation."""
    x = ca.SX.sym("x", 6)
    th = x[4]
    s = th - ca.pi / 3
    p = ca.vertcat(s, 5 * ca.cos(0.6 * s))
    dp = ca.jacobian(p, th)
    xi = ca.vertcat(x[0:2] - p, x[2:4] - dp * x[5])
    return ca.Function("xi", [x], [xi]), ca.Function("p", [th], [p])


class RobotIpoptMPFC:
    """The OCP of the module docstring as one `casadi.Opti` problem, built once.

    ``solve(xa0, x_guess, u_guess)`` sets the measured state (a parameter) and the
    initial guess and runs Ipopt. With ``warm_start_init_point`` the multipliers of
    the previous solve (or ``lam_g_guess``) are passed to Ipopt as well.

    Tolerances: Ipopt's defaults constr_viol_tol = compl_inf_tol = 1e-4 would accept
    points well outside the bounds; both default to ``tol`` here. ``objective`` is
    Ipopt's f, the stage cost h sum r^T W r.
    """

    def __init__(self, P_xi, c: float, A_z, b_z, params: TwoLinkArmParams | None = None,
                 horizon: float = 0.75, intervals: int = 30, tol: float = 1e-10,
                 constr_viol_tol: float | None = None, max_iter: int = 3000,
                 warm_start_init_point: bool = False, ipopt_options: dict | None = None):
        self.params = params or TwoLinkArmParams(g2=G2)
        N = self.N = int(intervals)
        self.h = horizon / N
        f, gravity = _robot_dynamics(self.params)
        F = _rk4(f).map(N)
        xi, path = _path_error()
        self.u_tilde = np.array(gravity(ca.vertcat(path(0.0), 0, 0, 0, 0))).reshape(-1)
        w = self.params.joint_speed_limit
        ub_u = self.params.torque_limit

        opti = self.opti = ca.Opti()
        X = self.X = opti.variable(6, N + 1)
        U = self.U = opti.variable(3, N)
        x0 = self.x0 = opti.parameter(6)
        H = self.H = opti.parameter(1, N)

        # Stage cost sum_k h_k r_k^T W r_k (no terminal cost).
        Xk = X[:, :N]
        E = xi.map(N)(Xk)
        ut = ca.repmat(ca.DM(self.u_tilde), 1, N)
        R = ca.vertcat(E, Xk[4, :], U[0:2, :] - ut, U[2, :])
        Wd = ca.repmat(ca.DM(Q_WEIGHTS + R_WEIGHTS), 1, N)
        self.stage_cost = ca.dot(H, ca.sum1(Wd * R * R))
        opti.minimize(self.stage_cost)

        opti.subject_to(X[:, 0] == x0)
        opti.subject_to(X[:, 1:] == F(Xk, U, H))
        opti.subject_to(opti.bounded(-ub_u, ca.vec(U[0:2, :]), ub_u))
        opti.subject_to(opti.bounded(-50, U[2, :], 50))
        opti.subject_to(opti.bounded(-w, ca.vec(X[2:4, 1:]), w))
        opti.subject_to(opti.bounded(-5.3, X[4, 1:], 0.0))
        opti.subject_to(X[5, 1:] >= 0.0)
        xiN = xi(X[:, N])
        self.P_xi, self.c = np.asarray(P_xi, float), float(c)
        self.A_z, self.b_z = np.asarray(A_z, float), np.asarray(b_z, float).reshape(-1)
        opti.subject_to(ca.bilin(ca.DM(self.P_xi), xiN, xiN) <= self.c ** 2)
        opti.subject_to(ca.DM(self.A_z) @ X[4:6, N] <= ca.DM(self.b_z))

        cv = tol if constr_viol_tol is None else constr_viol_tol
        options = {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter,
                   "constr_viol_tol": cv, "compl_inf_tol": cv}
        if warm_start_init_point:
            options.update(warm_start_init_point="yes", warm_start_bound_push=1e-9,
                           warm_start_slack_bound_push=1e-9, warm_start_mult_bound_push=1e-9,
                           mu_init=1e-6)
        options.update(ipopt_options or {})
        opti.solver("ipopt", {"print_time": False}, options)
        self.warm_start_init_point = warm_start_init_point
        self._lam_g = None
        self._dynamics = F
        self._stage = ca.Function("J", [X, U, H], [self.stage_cost])
        self._xi = xi

    def steps(self, steps=None) -> np.ndarray:
        """The interval lengths h_k (default all T_p / N)."""
        return np.full(self.N, self.h) if steps is None else np.asarray(steps, float).reshape(-1)

    def solve(self, xa0, x_guess=None, u_guess=None, lam_g_guess=None, steps=None) -> dict:
        """Solve from xa0 (6,); guesses (N+1, 6) and (N, 3), default xa0 and (ũ, 0);
        ``steps``: the interval lengths (default uniform)."""
        opti, N = self.opti, self.N
        opti.set_value(self.H, self.steps(steps))
        xa0 = np.asarray(xa0, float).reshape(6)
        x = np.tile(xa0, (N + 1, 1)) if x_guess is None else np.asarray(x_guess, float)
        u = (np.tile(np.r_[self.u_tilde, 0.0], (N, 1)) if u_guess is None
             else np.asarray(u_guess, float))
        opti.set_value(self.x0, xa0)
        opti.set_initial(self.X, x.T)
        opti.set_initial(self.U, u.T)
        lam = lam_g_guess if lam_g_guess is not None else self._lam_g
        if self.warm_start_init_point and lam is not None:
            opti.set_initial(opti.lam_g, lam)
        t0 = time.perf_counter()
        sol = opti.solve_limited()
        elapsed = time.perf_counter() - t0
        stats = opti.stats()
        self._lam_g = np.array(sol.value(opti.lam_g)).reshape(-1)
        x, u = np.array(sol.value(self.X)).T, np.array(sol.value(self.U)).reshape(3, N).T
        return dict(x=x, u=u, objective=float(sol.value(opti.f)),
                    success=bool(stats["success"]),
                    status=stats["return_status"], iterations=int(stats["iter_count"]),
                    solve_time=elapsed, ipopt_time=float(stats.get("t_wall_total", np.nan)),
                    lam_g=self._lam_g)

    def evaluate(self, x, u, steps=None) -> dict:
        """Objective and constraint violations of a trajectory (N+1, 6), (N, 3).

        ``objective`` = h sum r^T W r; the violations are ``defect``
        max |xa_{k+1} - RK4(xa_k, ua_k)|, ``input`` (box), ``speed`` (|q'| <= 1.5π at
        nodes 1..N), ``path_state`` (Z at nodes 1..N), ``ellipsoid`` ξ_N^T P ξ_N - c^2
        and ``polytope`` max(A_z z_N - b_z), positive parts.
        """
        H = self.steps(steps)[None, :]
        z_out = np.r_[-5.3 - x[1:, 4], x[1:, 4], -x[1:, 5]]
        x, u = np.asarray(x, float), np.asarray(u, float)
        speed = np.abs(x[1:, 2:4]) - self.params.joint_speed_limit
        ub = np.r_[self.params.torque_limit, self.params.torque_limit, 50.0]
        xi = np.array(self._xi(x[-1])).reshape(-1)
        return dict(
            objective=float(self._stage(x.T, u.T, H)),
            speed=float(np.max(np.maximum(speed, 0.0))),
            defect=float(np.abs(np.array(self._dynamics(x[:-1].T, u.T, H)).T - x[1:]).max()),
            input=float(np.maximum(np.abs(u) - ub, 0.0).max()),
            path_state=float(np.max(np.maximum(z_out, 0.0))),
            ellipsoid=max(float(xi @ self.P_xi @ xi) - self.c ** 2, 0.0),
            polytope=max(float((self.A_z @ x[-1, 4:] - self.b_z).max()), 0.0))
