"""Tracking NMPC (3.15), the 2-DoF controller of 3.5.5 and output tracking (3.5).

The CSTR design here is computed on δt = 1e-2 min (fast); the checks are the theory's:
the terminal region holds at the end of every prediction, the reference is the optimum
when the plant sits on it, the NMPC's cost is no larger than that of the terminal law
when the latter is feasible (Lemma 3.5's argument), η of (3.50) enters the cost and pulls
the end state in, L~_t is positively invariant under the 2-DoF law, and Example 3.1 is
not output trackable.
"""

import numpy as np
import pytest
from pydrake.symbolic import Variable
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_mpfc.bounds import Box
from drake_mpfc.controllers.tracking import TrackingNMPC, TwoDofController, TwoDofLaw
from drake_mpfc.design.level_sets import design_level_sets
from drake_mpfc.design.symbolic_systems import SymbolicPath
from drake_mpfc.design.trackability import output_trackable
from drake_mpfc.ocp.shooting import rk4, simulate
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.plants.base import PlantModel
from drake_mpfc.plants.cstr import Cstr
from drake_mpfc.problems import (
    TimeVaryingTerminalRegion,
    Tracking,
    TrackingProblem,
    ZeroTerminalConstraint,
)
from drake_mpfc.thesis.cstr import CSTR_Q_F, CSTR_R_F, cstr_riccati
from drake_mpfc.thesis.double_integrator import double_integrator_system

SCALES = dict(state_scale=[0.1, 10.0], input_scale=[10.0])


@pytest.fixture(scope="module")
def design():
    riccati = cstr_riccati(dt=1e-2)
    return riccati, design_level_sets(riccati)


def make_problem(design, **kw):
    riccati, ls = design
    ref = riccati.reference
    args = dict(model=ref.model, reference=ref, Q=CSTR_Q_F, R=CSTR_R_F, horizon=1.0,
                intervals=20, terminal=ls,
                terminal_law=TwoDofLaw(ref, riccati.K_at, ref.model.input_bounds), **SCALES)
    args.update(kw)
    return TrackingProblem(**args)


def make_nmpc(design, period=0.01, **kw):
    return TrackingNMPC(make_problem(design, **kw), period, SQPOptions(max_iterations=50))


def level(design, t, x):
    """V(t, x - x_r(t)) / π~²(t): <= 1 inside L~_t."""
    riccati, ls = design
    e = np.asarray(x) - riccati.reference.state(np.array(t))
    return float(riccati.V(t, e) / ls.pi_tilde_at(t) ** 2)


def discrete_cost(design, t, x, u, h=0.05):
    """h Σ ||x_j - x_r||²_Q + ||u_j - u_r||²_R on the OCP grid (the OCP's own quadrature)."""
    ref = design[0].reference
    tj = t + h * np.arange(u.shape[0])
    x_r, u_r = ref.state_and_input(tj)
    e, w = x[:-1] - x_r, u - u_r
    return h * float(np.sum(e @ CSTR_Q_F * e) + np.sum(w @ CSTR_R_F * w))


# --------------------------------------------------------------------- the object face
@pytest.mark.parametrize("t, x0", [(0.0, (0.5, 360.0)), (4.0, (0.62, 340.0)),
                                   (17.5, (0.4, 356.0))])
def test_prediction_ends_in_the_terminal_region(design, t, x0):
    ctrl = make_nmpc(design)
    d = ctrl.solve(x0, t=t)
    model = design[0].reference.model
    assert d.status.success and not d.status.fallback
    # (3.15e): e(t + T_p) in L~_{t+T_p}, computed from the design, not from the OCP's set
    assert level(design, t + 1.0, d.x_pred[-1]) <= 1.0 + 1e-6
    assert ctrl.terminal_violation(d) <= 1e-6
    # hard input bounds, and the prediction is a solution of the model (RK4 on the grid)
    assert np.all(d.u_pred >= 270 - 1e-9) and np.all(d.u_pred <= 350 + 1e-9)
    defect = np.abs(simulate(model, x0, d.u_pred, 0.05) - d.x_pred) / [0.1, 10.0]
    assert np.max(defect) <= 1e-5  # continuity defects (scaled) of the SQP's solution
    np.testing.assert_allclose(d.x_pred[0], x0)


def test_on_the_reference_the_reference_is_optimal(design):
    """F(t, 0, u_r) = 0 (Corollary 3.1 ii): after T the reference is a zero-cost solution."""
    ref = design[0].reference
    ctrl = make_nmpc(design)
    x_T, u_T = ref.state_and_input(np.array(20.0))
    d = ctrl.solve(x_T, t=20.0)
    assert d.status.success
    np.testing.assert_allclose(d.u_pred[:, 0], u_T[0], atol=1e-5)
    np.testing.assert_allclose(d.x_pred, np.tile(x_T, (21, 1)), atol=1e-7)
    # during the transition u_r varies inside an interval: the optimum stays within the
    # variation of u_r over one interval of the grid
    x5 = ref.state(np.array(5.0))
    d = ctrl.solve(x5, t=5.0)
    u_r = ref.input(5.0 + 0.05 * np.arange(20))[:, 0]
    spread = np.max(np.abs(np.diff(ref.input(np.linspace(5.0, 6.0, 201))[:, 0]))) * 10
    assert np.max(np.abs(d.u_pred[:, 0] - u_r)) <= spread + 1e-3


def test_nmpc_cost_is_not_above_the_terminal_law(design):
    """Inside L~_t the 2-DoF law is feasible for the OCP (constraints and L~ hold along
    it); the NMPC optimum costs at most as much (the argument behind Lemma 3.5)."""
    riccati, ls = design
    ref, model = riccati.reference, riccati.reference.model
    law = TwoDofLaw(ref, riccati.K_at, model.input_bounds)
    ctrl = make_nmpc(design)
    M, radius = ls.terminal_region(2.0)
    w, U = np.linalg.eigh(M)
    e0 = 0.8 * radius * U[:, 0] / np.sqrt(w[0])  # along the long axis of L~_2
    x0 = ref.state(np.array(2.0)) + e0
    xs, us = [x0], []
    for j in range(20):  # the law held on each interval of the OCP grid
        us.append(law(2.0 + 0.05 * j, xs[-1]))
        xs.append(rk4(model, xs[-1], us[-1], 0.05))
    xs, us = np.array(xs), np.array(us)
    assert level(design, 3.0, xs[-1]) <= 1.0  # feasible for the discretised OCP
    assert np.max(model.state_bounds.violation(xs)) == 0.0
    d = ctrl.solve(x0, t=2.0)
    assert d.status.success
    nmpc = discrete_cost(design, 2.0, d.x_pred, d.u_pred)
    assert nmpc <= discrete_cost(design, 2.0, xs, us) + 1e-8
    assert d.solution.objective == pytest.approx(nmpc, rel=1e-9, abs=1e-12)


def test_state_dependent_end_penalty(design):
    """(3.50): the objective is the stage cost plus η eᵀ(P + I)e at t + T_p, and a larger η
    does not move the optimal end state away from the reference."""
    riccati, ls = design
    t, x0 = 6.0, (0.55, 345.0)
    ends = {}
    for eta in (0.0, 1.0, 100.0):
        ctrl = make_nmpc(design, end_penalty_weight=eta)
        d = ctrl.solve(x0, t=t)
        assert d.status.success
        e_end = d.x_pred[-1] - riccati.reference.state(np.array(t + 1.0))
        V_end = float(riccati.V(t + 1.0, e_end))
        stage = discrete_cost(design, t, d.x_pred, d.u_pred)
        assert d.solution.objective == pytest.approx(stage + eta * V_end, rel=1e-8)
        ends[eta] = V_end
    assert ends[100.0] <= ends[1.0] + 1e-12 <= ends[0.0] + 2e-12
    assert ends[100.0] < 0.5 * ends[0.0]


def test_without_terminal_constraint_or_with_a_zero_one(design):
    ref = design[0].reference
    d = make_nmpc(design, terminal=None, terminal_law=None).solve((0.5, 355.0), t=1.0)
    assert d.status.success
    ctrl = make_nmpc(design, terminal=ZeroTerminalConstraint())
    d = ctrl.solve((0.55, 347.0), t=1.0)
    assert d.status.success
    np.testing.assert_allclose(d.x_pred[-1], ref.state(np.array(2.0)), atol=1e-6)
    assert ctrl.terminal_violation(d) <= 1e-6


# --------------------------------------------------------------------- output tracking
class DoubleIntegrator(PlantModel):
    """x1' = x2, x2' = u, y = x1 (Example 3.1)."""

    nx, nu, ny = 2, 1, 1
    state_names, input_names = ("x1", "x2"), ("u",)

    def __init__(self):
        self.state_bounds = Box([-np.inf, -5.0], [np.inf, 5.0])
        self.input_bounds = Box([-10.0], [10.0])

    def f(self, x, u):
        x, u = self.broadcast(x, u)
        return np.stack([x[..., 1], u[..., 0]], axis=-1)

    def jacobians(self, x, u):
        x, u = self.broadcast(x, u)
        A = np.broadcast_to(np.array([[0.0, 1.0], [0.0, 0.0]]), x.shape[:-1] + (2, 2))
        B = np.broadcast_to(np.array([[0.0], [1.0]]), x.shape[:-1] + (2, 1))
        return A.copy(), B.copy()

    def h(self, x):
        return np.asarray(x, dtype=float)[..., :1]

    def output_jacobian(self, x):
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(np.array([[1.0, 0.0]]), x.shape[:-1] + (1, 2)).copy()


class Ramp:
    """y_r = t with x_r = (t, 1), u_r = 0."""

    def state(self, t):
        t = np.asarray(t, dtype=float)
        return np.stack([t, np.ones_like(t)], axis=-1)

    def input(self, t):
        return np.zeros(np.shape(t) + (1,))

    def output(self, t):
        return np.asarray(t, dtype=float)[..., None]


def test_example_3_1_is_not_output_trackable():
    system = double_integrator_system()
    t = Variable("t")
    report = output_trackable(system, SymbolicPath([t], t), 1.0, [1.0, 0.0])
    assert not report and report.relative_degree == (2,)
    assert "not output trackable" in report.message
    assert output_trackable(system, SymbolicPath([t], t), 1.0, [1.0, 1.0])


def output_problem(**kw):
    args = dict(model=DoubleIntegrator(), reference=Ramp(), Q=[[10.0]], R=[[0.1]],
                horizon=1.0, intervals=20, tracking=Tracking.OUTPUT,
                terminal=ZeroTerminalConstraint(), state_scale=[1.0, 1.0], input_scale=[1.0])
    args.update(kw)
    return TrackingProblem(**args)


def test_zero_terminal_output_constraint_corollary_3_1():
    """y(t_k + T_p) = y_r(t_k + T_p), also from the state of Example 3.1 (where the system is
    not output trackable: the OCP is feasible, only the convergence guarantee is lost)."""
    ctrl = TrackingNMPC(output_problem(), 0.05)
    d = ctrl.solve([1.0, 0.0], t=1.0)
    assert d.status.success
    assert d.x_pred[-1, 0] == pytest.approx(2.0, abs=1e-7)
    assert ctrl.terminal_violation(d) <= 1e-7
    # closed loop with the object face: the output error vanishes
    x, prev, model = np.array([0.0, 0.0]), None, DoubleIntegrator()
    for k in range(100):
        d = ctrl.solve(x, t=0.05 * k, previous=prev)
        assert d.status.success
        x, prev = rk4(model, x, d.u, 0.05), d
    assert abs(x[0] - 5.0) < 1e-4 and abs(x[1] - 1.0) < 1e-3


# --------------------------------------------------------------------- as Drake systems
def test_nmpc_in_a_diagram(design):
    ref = design[0].reference
    builder = DiagramBuilder()
    plant = builder.AddSystem(Cstr(ref.model, x0=[0.7, 350.0]))
    ctrl = builder.AddSystem(make_nmpc(design))
    builder.Connect(plant.get_state_output_port(), ctrl.get_estimated_state_input_port())
    builder.Connect(ctrl.get_control_output_port(), plant.get_control_input_port())
    x_log = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    r_log = LogVectorOutput(ctrl.get_reference_output_port(), builder, 0.01)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = ctrl.GetMyContextFromRoot(sim.get_context())
    levels = []
    for t in np.arange(0.01, 1.5 + 1e-9, 0.01):
        sim.AdvanceTo(t)
        d = ctrl.decision(ctx)
        assert d.status.success and not d.status.fallback
        levels.append(level(design, d.t + 1.0, d.x_pred[-1]))
    assert max(levels) <= 1.0 + 1e-6
    logged = x_log.FindLog(sim.get_context())
    t, x = logged.sample_times(), logged.data().T
    np.testing.assert_allclose(r_log.FindLog(sim.get_context()).data().T, ref.state(t))
    e = np.abs(x - ref.state(t))
    assert np.all(e[-1] < 0.1 * e[0])  # after 1.5 T_p
    assert np.max(ref.model.state_bounds.violation(x)) == 0.0


def test_two_dof_controller_output(design):
    riccati, _ = design
    ref = riccati.reference
    law = TwoDofLaw(ref, riccati.K_at, ref.model.input_bounds)
    system = TwoDofController(law)
    ctx = system.CreateDefaultContext()
    for t, x in [(3.0, [0.61, 344.5]), (9.0, [0.5, 352.0]), (30.0, [0.45, 352.0]),
                 (3.0, [0.6, 380.0])]:
        ctx.SetTime(t)
        system.get_estimated_state_input_port().FixValue(ctx, x)
        x_r, u_r = ref.state_and_input(np.array(t))
        K = -0.5 / CSTR_R_F[0, 0] * riccati.B_at(t)[:, 0] @ (riccati.P_at(t) - np.eye(2))
        expected = np.clip(K @ (np.array(x) - x_r) + u_r[0], 270.0, 350.0)  # (3.24), clip
        u = system.get_control_output_port().Eval(ctx)
        assert u[0] == pytest.approx(expected, abs=1e-9)
    assert u[0] == 270.0  # a hot reactor saturates the coolant


def test_sampled_two_dof_controller_holds_between_samples(design):
    riccati, _ = design
    ref = riccati.reference
    law = TwoDofLaw(ref, riccati.K_at, ref.model.input_bounds)
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource([0.62, 345.0]))
    ctrl = builder.AddSystem(TwoDofController(law, period=0.5))
    builder.Connect(src.get_output_port(), ctrl.get_estimated_state_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    cctx = ctrl.GetMyContextFromRoot(sim.get_context())
    for t, sample in [(0.2, 0.0), (0.7, 0.5), (3.1, 3.0)]:
        sim.AdvanceTo(t)
        u = ctrl.get_control_output_port().Eval(cctx)
        assert u == pytest.approx(law(sample, [0.62, 345.0]), abs=1e-12)


def test_terminal_region_is_invariant_under_the_two_dof_controller(design):
    """(3.44c-d): from the boundary of L~_t (scaled by 0.95) at t = 0 the 2-DoF loop, here
    in a Diagram with the continuous-time law, stays in L~_t."""
    riccati, ls = design
    ref = riccati.reference
    M, radius = ls.terminal_region(0.0)
    w, U = np.linalg.eigh(M)
    for axis in (0, 1):
        x0 = ref.state(np.array(0.0)) + 0.95 * radius * U[:, axis] / np.sqrt(w[axis])
        builder = DiagramBuilder()
        plant = builder.AddSystem(Cstr(ref.model, x0=x0))
        ctrl = builder.AddSystem(TwoDofController(TwoDofLaw(ref, riccati.K_at,
                                                            ref.model.input_bounds)))
        builder.Connect(plant.get_state_output_port(), ctrl.get_estimated_state_input_port())
        builder.Connect(ctrl.get_control_output_port(), plant.get_control_input_port())
        log = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
        diagram = builder.Build()
        sim = Simulator(diagram)
        ResetIntegratorFromFlags(sim, "runge_kutta5", 0.01).set_target_accuracy(1e-10)
        sim.AdvanceTo(6.0)
        data = log.FindLog(sim.get_context())
        t, x = data.sample_times(), data.data().T
        ratio = riccati.V(t, x - ref.state(t)) / ls.pi_tilde_at(t) ** 2
        assert ratio[0] == pytest.approx(0.95**2, rel=1e-6)
        assert np.max(ratio) <= 1.0 + 1e-3


# --------------------------------------------------------------------- bad input
def test_bad_input_is_refused(design):
    riccati, ls = design
    ref = riccati.reference
    with pytest.raises(ValueError, match="positive definite"):
        make_problem(design, Q=[[1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match="2x2 matrix|vector of 2"):
        make_problem(design, Q=np.eye(3))
    with pytest.raises(ValueError, match="horizon"):
        make_problem(design, horizon=0.0)
    with pytest.raises(ValueError, match="needs the terminal region"):
        make_problem(design, terminal=None, end_penalty_weight=1.0)
    with pytest.raises(ValueError, match="radius .*must be positive"):
        make_problem(design, terminal=TimeVaryingTerminalRegion(lambda t: (np.eye(2), 0.0)))
    with pytest.raises(ValueError, match="positive definite"):
        make_problem(design, terminal=TimeVaryingTerminalRegion(lambda t: (-np.eye(2), 1.0)))
    with pytest.raises(ValueError, match="η"):
        make_problem(design, end_penalty_weight=-1.0)
    with pytest.raises(TypeError, match="state"):
        make_problem(design, reference=object())
    with pytest.raises(TypeError, match="terminal must be"):
        make_problem(design, terminal="level_set")
    with pytest.raises(ValueError, match="state tracking"):
        output_problem(terminal=TimeVaryingTerminalRegion(lambda t: (np.eye(2), 1.0)))
    with pytest.raises(ValueError, match="exceeds the horizon"):
        TrackingNMPC(make_problem(design), period=2.0)
    with pytest.raises(ValueError, match="shape"):
        TwoDofLaw(ref, lambda t: np.zeros((2, 2)), ref.model.input_bounds)
    with pytest.raises(ValueError, match="period"):
        TwoDofController(TwoDofLaw(ref, riccati.K_at, ref.model.input_bounds), period=-1.0)
    ctrl = make_nmpc(design)
    with pytest.raises(ValueError, match="estimated_state"):
        ctrl.solve([0.5, np.nan], t=0.0)
