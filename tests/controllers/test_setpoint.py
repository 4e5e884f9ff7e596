"""Set-point NMPC (2.3) on the Henson–Seborg CSTR, as an object and in a Diagram."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_mpfc.controllers.setpoint import SetPointNMPC
from drake_mpfc.plants.cstr import Cstr, CstrModel
from drake_mpfc.problems import EllipsoidTerminalRegion, SetPointProblem, ZeroTerminalConstraint

MODEL = CstrModel()
T_S, TC_S = MODEL.steady_state(0.6)
X_S, U_S = np.array([0.6, float(T_S)]), np.array([float(TC_S)])


def make_controller(period=0.05, **kw):
    args = dict(Q=np.diag([60.7, 2.5]), R=[1e-3], horizon=1.0, intervals=20,
                P=np.diag([600.0, 25.0]), state_scale=[0.1, 10.0], input_scale=[10.0])
    args.update(kw)
    return SetPointNMPC(SetPointProblem(MODEL, X_S, U_S, **args), period)


def test_closed_loop_converges_with_bounds_held():
    ctrl = make_controller()
    builder = DiagramBuilder()
    plant = builder.AddSystem(Cstr(MODEL, x0=[0.45, 352.0]))
    builder.AddSystem(ctrl)
    builder.Connect(plant.get_state_output_port(), ctrl.get_estimated_state_input_port())
    builder.Connect(ctrl.get_control_output_port(), plant.get_control_input_port())
    x_log = LogVectorOutput(plant.get_state_output_port(), builder, 0.05)
    u_log = LogVectorOutput(ctrl.get_control_output_port(), builder, 0.05)
    diagram = builder.Build()
    sim = Simulator(diagram)
    statuses = []
    ctx = ctrl.GetMyContextFromRoot(sim.get_context())
    for t in np.arange(0.05, 4.0 + 1e-9, 0.05):
        sim.AdvanceTo(t)
        statuses.append(ctrl.get_solver_status_output_port().Eval(ctx))
    x = x_log.FindLog(sim.get_context()).data()
    u = u_log.FindLog(sim.get_context()).data()
    assert np.abs(x[:, -1] - X_S).max() < 1e-3
    assert np.all(u >= 270 - 1e-9) and np.all(u <= 350 + 1e-9)
    assert all(s.success and not s.fallback for s in statuses)
    err = np.linalg.norm((x - X_S[:, None]) / [[0.1], [10.0]], axis=0)
    assert err[-1] < 0.05 * err[0]


def test_object_face_and_zero_terminal_constraint():
    ctrl = make_controller(terminal=ZeroTerminalConstraint())
    d = ctrl.solve([0.55, 346.0])
    assert d.status.success
    np.testing.assert_allclose(d.x_pred[-1], X_S, atol=1e-6)
    assert np.all(d.u_pred >= 270 - 1e-9) and np.all(d.u_pred <= 350 + 1e-9)


def test_failed_solve_falls_back_without_raising():
    # A zero terminal constraint unreachable from far away in a short horizon.
    ctrl = make_controller(terminal=ZeroTerminalConstraint(), horizon=0.05, intervals=2,
                           period=0.05)
    d = ctrl.solve([0.2, 390.0])
    assert d.status.fallback and not d.status.success
    np.testing.assert_allclose(d.u, U_S)
    d2 = ctrl.solve([0.2, 390.0], t=0.05, previous=d)
    assert d2.status.fallback


@pytest.mark.parametrize("kw, error, match", [
    (dict(Q=np.diag([-1.0, 1.0])), ValueError, "positive semidefinite"),
    (dict(R=[0.0]), ValueError, "positive definite"),
    (dict(period=2.0), ValueError, "must not exceed"),
    (dict(terminal="box"), TypeError, "terminal must be"),
    (dict(terminal=EllipsoidTerminalRegion(np.eye(3), 1.0)), ValueError, "2x2"),
])
def test_bad_input_refused(kw, error, match):
    with pytest.raises(error, match=match):
        make_controller(**kw)


def test_not_a_steady_state_refused():
    with pytest.raises(ValueError, match="steady state"):
        SetPointProblem(MODEL, [0.6, 300.0], U_S, Q=np.eye(2), R=[1.0], horizon=1)


def test_nan_measurement_refused_by_object_face():
    with pytest.raises(ValueError, match="finite"):
        make_controller().solve([np.nan, 340.0])
