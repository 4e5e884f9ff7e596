"""The OCP grid fixed in time (δ < h): interval lengths, shifting, the SQP on it.

With nodes at t_0 + j h and samples every δ = h / k, the first interval runs to the
next grid instant; the previous prediction, moved onto the new grid, keeps its nodes
and its inputs, so it stays a plan (the reason for the grid: the end of the path).
"""


import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.controllers.base import Decision
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.controllers.status import SolverStatus
from drake_mpfc.ocp.sets import TerminalPolytope
from drake_mpfc.ocp.shooting import rk4, rk4_with_sensitivities, simulate
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import ship_mpfc as ship


@pytest.fixture(scope="module")
def robot(robot_peer):
    return robot_peer.robot_problem(intervals=6, horizon=0.15)


def decision(offsets, t=0.0):
    N = len(offsets) - 1
    x = np.c_[np.asarray(offsets, float), 10.0 * np.asarray(offsets, float)]
    u = np.arange(N, dtype=float)[:, None]
    status = SolverStatus(True, False, 1, 0.0, 0.0, "test")
    return Decision(t=t, u=u[0], v=np.zeros(0), x_pred=x, u_pred=u, step=0.025,
                    status=status, offsets=np.asarray(offsets, float))


def test_grid_instants_stay_fixed_while_the_samples_move(robot):
    ctrl = robot.controller(SQPOptions(max_iterations=1), period=0.005)
    h = ctrl.ocp.step
    assert ctrl.fixed_grid and h == pytest.approx(0.025)
    for k in range(12):
        t = 0.3 + k * 0.005
        steps, offsets = ctrl.grid(t, origin=0.3)
        assert steps.size == ctrl.ocp.intervals
        np.testing.assert_allclose(steps[1:], h)
        assert 0.005 - 1e-12 <= steps[0] <= h + 1e-12
        nodes = t + offsets[1:] - 0.3
        np.testing.assert_allclose(nodes / h, np.round(nodes / h), atol=1e-9)


def test_the_grids_of_each_cycle_repeat_to_the_bit(robot):
    """The samples k δ of one interval h and those of later ones give the same first
    intervals, bit for bit (t mod h differs in its last bits from cycle to cycle), so
    the RK4 maps of the linear timing law are computed once per grid, not per sample."""
    ctrl = robot.controller(SQPOptions(max_iterations=1), period=0.005)
    first = {k: ctrl.grid(k * 0.005, origin=0.0)[0][0] for k in range(60)}
    for k in range(5, 60):
        assert first[k] == first[k % 5], (k, first[k] - first[k % 5])
    assert sorted({first[k] for k in range(5)}) == pytest.approx([0.005, 0.01, 0.015,
                                                                  0.02, 0.025], abs=1e-12)


def test_fixed_grid_needs_an_interval_that_is_a_multiple_of_the_period(robot):
    with pytest.raises(ValueError, match="multiple"):
        MPFC(robot.problem, 0.01, SQPOptions(), fixed_grid=True)  # h = 2.5 δ
    assert not robot.controller(SQPOptions(), period=0.01).fixed_grid
    assert not robot.controller(SQPOptions(), period=0.025).fixed_grid  # δ = h: uniform


def test_shift_onto_the_fixed_grid_keeps_nodes_and_inputs():
    d = decision([0.0, 0.015, 0.04, 0.065, 0.09])  # a first interval of 15 ms
    x, u = d.shifted(0.005, [0.0, 0.01, 0.035, 0.06, 0.085])
    np.testing.assert_allclose(x[1:-1, 0], d.x_pred[1:-1, 0] - 0.0)  # the same instants
    np.testing.assert_allclose(x[0], [0.005, 0.05])  # interpolated inside the first interval
    np.testing.assert_array_equal(u[:, 0], [0, 1, 2, 3])
    # held beyond the horizon, inputs piecewise constant on the old grid
    x, u = d.shifted(0.02, [0.0, 0.02, 0.045, 0.07, 0.095])
    np.testing.assert_array_equal(u[:, 0], [1, 2, 3, 3])
    assert x[-1, 0] == pytest.approx(0.09)
    assert [d.input_at(t)[0] for t in (0.0, 0.0149, 0.015, 0.05, 1.0)] == [0, 0, 1, 2, 3]


class _Drift:
    """x' = (x_2, u) (a double integrator): its RK4 steps are exact."""

    nx, nu = 2, 1

    def f(self, x, u):
        return np.stack([x[..., 1], u[..., 0]], axis=-1)


class _Blowup(_Drift):
    def f(self, x, u):
        return np.full(np.shape(x), np.inf)


class _Refuses(_Drift):
    def f(self, x, u):
        raise ValueError("outside the model's domain")


def test_the_tail_beyond_the_horizon_is_integrated_under_the_held_input():
    d = decision([0.0, 0.025, 0.05, 0.075, 0.1])
    offsets = [0.0, 0.025, 0.05, 0.075, 0.1]
    held, _ = d.shifted(0.06, offsets)
    x, u = d.shifted(0.06, offsets, _Drift(), substeps=2)
    np.testing.assert_array_equal(u[:, 0], [2, 3, 3, 3])  # the last input held
    np.testing.assert_array_equal(x[:2], held[:2])  # inside the old horizon: as before
    # beyond it (τ = 0.11, 0.135, 0.16): from x_N = (0.1, 1) under u = 3 (exact for RK4)
    for j, tau in ((2, 0.11), (3, 0.135), (4, 0.16)):
        dt = tau - 0.1
        np.testing.assert_allclose(x[j], [0.1 + dt + 1.5 * dt**2, 1.0 + 3.0 * dt], rtol=1e-12)
    assert np.all(held[2:] == d.x_pred[-1])  # (held: the defect the integration removes)
    # a model that is not finite there, or refuses the state, leaves the tail held, and
    # so does a tail that leaves the state bounds (the first state's upper bound 0.12)
    np.testing.assert_array_equal(d.shifted(0.06, offsets, _Blowup())[0], held)
    np.testing.assert_array_equal(d.shifted(0.06, offsets, _Refuses())[0], held)
    bounds = Box([-np.inf, -np.inf], [0.12, np.inf])
    np.testing.assert_array_equal(d.shifted(0.06, offsets, _Drift(), 2, bounds)[0], held)
    wide = Box([-np.inf, -np.inf], [0.2, np.inf])
    np.testing.assert_array_equal(d.shifted(0.06, offsets, _Drift(), 2, wide)[0], x)


def test_the_ships_warm_start_continues_the_plan_with_its_model():
    """δ = 60 s appends three 20 s intervals a sample: the warm start's tail follows the
    OCP's model under the held input, without the shooting defects of a held state."""
    config = ship.Config()
    ctrl = ship.controller(config)
    d = ctrl.solve(np.array(config.x0), ship.initial_path_state(config, ctrl.problem), 0.0)
    o, t = ctrl.ocp, config.period
    steps, offsets = ctrl.grid(t, d.memory["grid_origin"])
    x, u = ctrl._warm_start(d, t, offsets)
    held, _ = d.shifted(t, offsets)
    tau = t + offsets
    beyond = np.flatnonzero(tau > d.grid[-1] + 1e-9)
    assert beyond.size == 3
    np.testing.assert_array_equal(x[: beyond[0]], held[: beyond[0]])
    xe, t0 = d.x_pred[-1], d.grid[-1]
    for j in beyond:  # from x_N, node by node
        xe = rk4(o.dynamics, xe, u[j - 1], tau[j] - t0, o.substeps)
        np.testing.assert_allclose(x[j], xe, rtol=1e-12)
        t0 = tau[j]

    def defects(xs):
        return np.abs(rk4(o.dynamics, xs[:-1], u, steps, o.substeps) - xs[1:])[beyond - 1]

    assert defects(x).max() < 1e-9 * np.abs(x).max()
    assert defects(held)[:, :2].max() > 100.0  # metres of the ship's position, per node


def test_a_tail_that_leaves_the_state_bounds_stays_held(robot):
    """The robot's short plan (T_p = 0.15 s) slows θ' towards its terminal set: its held
    input integrated over the appended interval would take θ' below 0."""
    ctrl = robot.controller(SQPOptions(), period=0.005)
    d = ctrl.solve(robot.x0, robot.z0, 0.0)
    o, t = ctrl.ocp, 0.025  # the grid shift: one interval appended
    steps, offsets = ctrl.grid(t, d.memory["grid_origin"])
    x, u = ctrl._warm_start(d, t, offsets)
    free = rk4(o.dynamics, d.x_pred[-1], u[-1], t + offsets[-1] - d.grid[-1], o.substeps)
    assert free[5] < o.state_bounds.lower[5] == 0.0
    np.testing.assert_array_equal(x, d.shifted(t, offsets)[0])


def test_shooting_with_one_step_per_interval_equals_separate_calls(robot):
    dyn = robot.controller().ocp.dynamics
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 6))
    u = rng.normal(size=(4, 3)) * [100, 100, 1]
    h = np.array([0.005, 0.025, 0.025, 0.04])
    Phi, A, B = rk4_with_sensitivities(dyn, x, u, h, 2)
    for k in range(4):
        Pk, Ak, Bk = rk4_with_sensitivities(dyn, x[k:k + 1], u[k:k + 1], h[k], 2)
        np.testing.assert_allclose(Phi[k], Pk[0], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(A[k], Ak[0], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(B[k], Bk[0], rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(rk4(dyn, x[k], u[k], h[k], 2), Pk[0], rtol=1e-14)
    xs = simulate(dyn, x[0], u, h)
    np.testing.assert_allclose(xs[2], rk4(dyn, xs[1], u[1], h[1]), rtol=1e-14)


def test_sqp_on_a_short_first_interval_solves_that_discretisation(robot):
    ctrl = robot.controller(SQPOptions(max_iterations=100, tolerance=1e-9), period=0.005)
    xa0 = np.r_[robot.x0 + ctrl.branch_offset(robot.x0, robot.z0), robot.z0]
    steps, _ = ctrl.grid(0.015, origin=0.0)
    assert steps[0] == pytest.approx(0.01)
    xg, ug = ctrl._cold_start(xa0, steps)
    sol = ctrl.solver.solve(xa0, xg, ug, steps=steps)
    assert sol.success, sol.status
    defects = sol.x[1:] - rk4(ctrl.ocp.dynamics, sol.x[:-1], sol.u, steps, ctrl.ocp.substeps)
    assert np.abs(defects).max() < 1e-8
    assert sol.x[1:, 5].min() >= -1e-9  # θ' >= 0, hard on the robot's Z
    with pytest.raises(ValueError, match="steps"):
        ctrl.solver.solve(xa0, xg, ug, steps=np.r_[-steps[0], steps[1:]])
    with pytest.raises(ValueError, match="steps"):
        ctrl.solver.solve(xa0, xg, ug, steps=steps[:-1])


def test_with_forward_motion_hard_theta_is_bounded_at_the_last_node_only(robot):
    """θ' >= 0 hard makes θ non-decreasing along a prediction, so Z's θ in [θ0, θ1]
    becomes θ_N <= θ1; every node of a solution still lies in [θ0, θ1]."""
    ctrl = robot.controller(SQPOptions(max_iterations=100, tolerance=1e-9), period=0.005)
    ocp = ctrl.ocp
    assert np.isinf(ocp.state_bounds.lower[4]) and np.isinf(ocp.state_bounds.upper[4])
    assert ocp.state_bounds.lower[5] == 0.0 and not ocp.soft_state_bounds[5]
    last = [ts for ts in ocp.terminal_sets if isinstance(ts, TerminalPolytope)
            and ts.A.shape[0] == 1 and ts.A[0, 4] == 1.0]
    assert len(last) == 1 and last[0].b[0] == robot.problem.path.domain[1]
    for theta0, speed in ((-0.05, 0.4), (-0.02, 0.6)):  # on the path, just before its end
        P = robot.problem.path.derivatives(np.array([theta0]), 1)[:, 0]
        xa0 = np.r_[P[0], P[1] * speed, theta0, speed]
        sol = ctrl.solver.solve(xa0, *ctrl._cold_start(xa0))
        assert sol.success, sol.status
        theta = sol.x[:, 4]
        assert np.all(np.diff(theta) >= -1e-12)
        assert theta.max() <= 1e-9 and sol.x[:, 5].min() >= -1e-9


class _Plain:
    """A model seen only through f and its Jacobians (no declared structure)."""

    def __init__(self, model):
        self.model, self.nx, self.nu = model, model.nx, model.nu

    def f(self, x, u):
        return self.model.f(x, u)

    def jacobians(self, x, u):
        return self.model.jacobians(x, u)


@pytest.mark.parametrize("substeps", [1, 3])
def test_shooting_through_the_declared_structure_equals_plain_rk4(robot, substeps):
    """Plant and timing law integrated part by part, the linear law by its constant RK4
    map: the same Phi, A, B as RK4 through the stacked f."""
    dyn = robot.controller().ocp.dynamics
    rng = np.random.default_rng(2)
    x = rng.normal(size=(5, 6))
    u = rng.normal(size=(5, 3)) * [100, 100, 1]
    for h in (0.025, np.array([0.005, 0.025, 0.025, 0.025, 0.04])):
        ours = rk4_with_sensitivities(dyn, x, u, h, substeps)
        plain = rk4_with_sensitivities(_Plain(dyn), x, u, h, substeps)
        for a, b in zip(ours, plain):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(rk4(dyn, x, u, h, substeps),
                                   rk4(_Plain(dyn), x, u, h, substeps), rtol=1e-13, atol=1e-14)
