"""The real-time iteration in its preparation and feedback phases (`drake_mpfc.ocp.rti`).

On the car of 5.1.4: a feedback on a QP prepared at the measured state is the one-iteration
SQP itself; a prepared QP the solver has set up again since is set up anew; a
preparation is fed back once; the MPFC prepares each next sample and its decisions are
those of the unprepared real-time iteration up to the QP's tolerance; a converged SQP
is split the same way and ends where the unprepared one does.
"""

from dataclasses import replace

import numpy as np
import pytest

from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.ocp.rti import RealTimeIteration
from drake_mpfc.ocp.shooting import rk4
from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import car_mpfc

RTI = SQPOptions(max_iterations=1)


@pytest.fixture(scope="module")
def car():
    c = car_mpfc.Config()
    return car_mpfc.problem(c), np.array(c.x0), np.array([c.theta0]), c.period


def warm(problem, period, x, z):
    """A controller after its converged first sample, and that decision."""
    ctrl = MPFC(problem, period, RTI)
    return ctrl, ctrl.solve(x, z, 0.0)


def guess_at(ctrl, d, t):
    steps, offsets = ctrl.grid(t, d.memory["grid_origin"])
    xg, ug = ctrl._warm_start(d, t, offsets)
    return xg, ug, steps


def test_feedback_at_the_predicted_state_is_the_one_iteration_sqp(car):
    problem, x, z, period = car
    ctrl, d = warm(problem, period, x, z)
    xg, ug, steps = guess_at(ctrl, d, period)
    x0 = xg[0].copy()
    ref = ctrl.solver.solve(x0, xg, ug, max_iterations=1, steps=steps)
    rti = RealTimeIteration(ctrl.solver)
    ours = rti.feedback(rti.prepare(xg, ug, steps=steps), x0)
    assert ours.status is ref.status
    np.testing.assert_allclose(ours.u, ref.u, rtol=0, atol=1e-9 * np.abs(ref.u).max())
    np.testing.assert_allclose(ours.x, ref.x, rtol=0, atol=1e-9 * np.abs(ref.x).max())


def prepared_next_sample(car):
    """(controller, guess, steps, its real-time iteration, the next sample prepared)."""
    problem, x, z, period = car
    ctrl, d = warm(problem, period, x, z)
    xg, ug, steps = guess_at(ctrl, d, period)
    rti = RealTimeIteration(ctrl.solver)
    return ctrl, xg, ug, steps, rti, rti.prepare(xg, ug, steps=steps)


def test_feedback_puts_the_measurement_into_the_initial_state(car):
    ctrl, xg, ug, steps, rti, prepared = prepared_next_sample(car)
    measured = xg[0] + 1e-3 * ctrl.ocp.state_scale
    sol = rti.feedback(prepared, measured)
    np.testing.assert_allclose(sol.x[0], measured, rtol=0, atol=1e-7 * np.abs(measured).max())
    # The step's first node continues by the linearised dynamics: the prediction is a
    # plan from the measurement, close to the one linearised there.
    ref = ctrl.solver.solve(measured, np.r_[[measured], xg[1:]], ug, max_iterations=1,
                            steps=steps)
    span = ctrl.ocp.input_bounds.upper - ctrl.ocp.input_bounds.lower
    span = np.where(np.isfinite(span), span, 1.0)
    assert np.max(np.abs(sol.u - ref.u) / span) < 1e-3


def test_a_stale_preparation_is_set_up_again_and_fed_back_once(car):
    problem, x, z, period = car
    ctrl, d = warm(problem, period, x, z)
    xg, ug, steps = guess_at(ctrl, d, period)
    rti = RealTimeIteration(ctrl.solver)
    fresh = rti.feedback(rti.prepare(xg, ug, steps=steps), xg[0])
    prepared = rti.prepare(xg, ug, steps=steps)
    ctrl.solver.solve(xg[0] + 0.1, xg + 0.1, ug, max_iterations=1, steps=steps)
    stale = rti.feedback(prepared, xg[0])
    np.testing.assert_allclose(stale.u, fresh.u, rtol=0, atol=1e-9 * np.abs(fresh.u).max())
    with pytest.raises(ValueError, match="once"):
        rti.feedback(prepared, xg[0])


def test_a_converged_sqp_is_split_too(car):
    """A prepared SQP fed back a measurement off the predicted state ends where the SQP
    solved from that measurement ends; its merit counts the initial-state rows' miss."""
    problem, x, z, period = car
    sqp = SQPOptions(max_iterations=50, tolerance=1e-8)
    ctrl = MPFC(problem, period, sqp)
    assert ctrl._rti is not None and ctrl._rti.qp_tolerance == sqp.qp_tolerance
    assert MPFC(problem, period, sqp, prepare=False)._rti is None
    d = ctrl.solve(x, z, 0.0)
    xg, ug, steps = guess_at(ctrl, d, period)
    measured = xg[0] + 1e-2 * ctrl.ocp.state_scale
    prepared = ctrl._rti.prepare(xg, ug, steps=steps)
    ours = ctrl._rti.feedback(prepared, measured)
    ref = ctrl.solver.solve(measured, np.r_[[measured], xg[1:]], ug, steps=steps)
    assert ours.converged and ref.converged
    assert ours.iterations > 1
    np.testing.assert_allclose(ours.x[0], measured, rtol=0, atol=1e-9)
    span = ctrl.ocp.input_bounds.upper - ctrl.ocp.input_bounds.lower
    span = np.where(np.isfinite(span), span, 1.0)
    assert np.max(np.abs(ours.u - ref.u) / span) < 1e-5
    assert ours.objective == pytest.approx(ref.objective, rel=1e-7)
    with pytest.raises(ValueError, match="qp_tolerance"):
        RealTimeIteration(MPFC(problem, period, RTI).solver, qp_tolerance=0.0)


def test_the_merit_counts_the_initial_state_miss(car):
    ctrl, xg, ug, _, rti, prepared = prepared_next_sample(car)
    J, soft, hard, viol = prepared.state.point
    shift = 1e-3 * ctrl.ocp.state_scale
    sol = rti.feedback(prepared, xg[0] + shift)
    miss = np.abs(shift / ctrl.solver.Dx)
    # the full-step real-time iteration reports its linearisation point's violation
    assert sol.constraint_violation == pytest.approx(max(viol, miss.max()), rel=1e-12)
    # and the line search's merit at that point with the measurement
    st = prepared.state
    assert ctrl.solver._merit(st, xg, ug, 1.0)[2] == pytest.approx(hard + miss.sum(),
                                                                   rel=1e-12)


def test_mpfc_prepares_each_next_sample(car):
    problem, x, z, period = car
    prepared = MPFC(problem, period, RTI, rti_qp_tolerance=1e-9)
    unprepared = MPFC(problem, period, RTI, prepare=False)  # one SQP iteration after each
    model = prepared.ocp.dynamics
    xa = np.r_[x, z]
    previous = {id(prepared): None, id(unprepared): None}
    span = prepared.ocp.input_bounds.upper - prepared.ocp.input_bounds.lower
    span = np.where(np.isfinite(span), span, 1.0)
    for k in range(6):
        ds = {}
        for ctrl in (prepared, unprepared):
            ds[id(ctrl)] = d = ctrl.solve(xa[:ctrl.nx], xa[ctrl.nx:], k * period,
                                          previous[id(ctrl)])
            previous[id(ctrl)] = d
            assert not d.status.fallback
        d, ref = ds[id(prepared)], ds[id(unprepared)]
        assert (d.status.preparation_time > 0) == (k > 0)
        assert ref.status.preparation_time == 0
        assert np.max(np.abs(d.u_pred - ref.u_pred) / span) < 1e-5
        xa = rk4(model, xa, np.r_[d.u, d.v], period, 5)


def test_a_previous_decision_it_did_not_prepare_for_is_solved_in_both_phases(car):
    problem, x, z, period = car
    ctrl, d = warm(problem, period, x, z)
    xa = rk4(ctrl.ocp.dynamics, np.r_[x, z], np.r_[d.u, d.v], period, 5)
    other = replace(d, x_pred=d.x_pred + 1e-9)  # not the decision it prepared for
    e = ctrl.solve(xa[:ctrl.nx], xa[ctrl.nx:], period, other)
    assert not e.status.fallback
    assert e.status.solve_time >= e.status.preparation_time > 0  # both in the wait
    ctrl, d = warm(problem, period, x, z)
    f = ctrl.solve(xa[:ctrl.nx], xa[ctrl.nx:], period, d)  # prepared for
    assert f.status.solve_time > 0 and f.status.preparation_time > 0
    span = ctrl.ocp.input_bounds.upper - ctrl.ocp.input_bounds.lower
    span = np.where(np.isfinite(span), span, 1.0)
    assert np.max(np.abs(e.u_pred - f.u_pred) / span) < 1e-5
