"""The terminal error evaluated in the stage's batched call (`ResidualCost.terminal_input`).

The SQP evaluates the MPFC residual at the nodes and at (x_N, ũ, 0) in one call and the
terminal sets read that row; set up at the same point with the row evaluated on its own,
the QP must be the same, for a linear output with the terminal region (the robot) and a
nonlinear one with the zero terminal constraint (the Cartesian arm).
"""

from __future__ import annotations

import numpy as np
import pytest

from drake_mpfc.ocp.sets import TerminalEllipsoid, TerminalEquality
from drake_mpfc.ocp.sqp import SQPOptions, SQPSolver
from drake_mpfc.problems.mpfc import mpfc_ocp
from drake_mpfc.scenarios import arm_cartesian as arm
from drake_mpfc.scenarios import robot_mpfc as robot


def _robot():
    pb = robot.problem(robot.Config(meshcat=False))
    lo = pb.path.domain[0]
    return pb, np.r_[pb.path(lo + 0.05) + [0.1, -0.2], 0.3, -0.1, lo + 0.05, 0.2]


def _arm():
    pb = arm.problem(arm.Config(terminal=True))
    lo = pb.path.domain[0]
    q0 = arm.inverse_kinematics(pb.path(lo + 0.1) + [0.05, -0.05])
    return pb, np.r_[q0, 0.2, -0.1, lo + 0.1, 0.3]


@pytest.fixture(scope="module", params=["robot", "arm"])
def case(request):
    pb, x0 = {"robot": _robot, "arm": _arm}[request.param]()
    ocp, _ = mpfc_ocp(pb)
    rng = np.random.default_rng(7)
    N = ocp.intervals
    x = x0 + rng.normal(scale=0.05, size=(N + 1, x0.size)) * np.r_[np.ones(4), 0.1, 1.0]
    u = np.r_[pb.input_reference, 0.5] + rng.normal(scale=1.0, size=(N, x0.size // 2))
    return pb, ocp, x0, x, u


def _set_up(ocp, x0, x, u, fused: bool):
    cost = ocp.stage_cost
    kept = cost.terminal_input, cost.terminal_row
    if not fused:
        cost.terminal_input = cost.terminal_row = None
    try:
        solver = SQPSolver(ocp, SQPOptions(max_iterations=10))
        point = solver.set_up_at(x0, x, u)
    finally:
        cost.terminal_input, cost.terminal_row = kept
    rows = []
    for _, binding, *_ in solver.qp.terminal_rows:
        e = binding.evaluator()
        A = e.A() if hasattr(e, "A") else e.GetDenseA()
        A = A.toarray() if hasattr(A, "toarray") else np.asarray(A)
        b = e.b() if hasattr(e, "b") else e.upper_bound()
        rows.append((A, np.asarray(b)))
    return point, rows


def test_the_fused_terminal_row_sets_up_the_same_qp(case):
    pb, ocp, x0, x, u = case
    assert ocp.stage_cost.terminal_input is not None
    fused, rows_fused = _set_up(ocp, x0, x, u, True)
    alone, rows_alone = _set_up(ocp, x0, x, u, False)
    assert len(rows_fused) == len(rows_alone) > 0
    for (A1, b1), (A2, b2) in zip(rows_fused, rows_alone):
        np.testing.assert_allclose(A1, A2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b1, b2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fused, alone, rtol=1e-12, atol=1e-14)


def test_the_remembered_row_is_read_once_and_only_for_its_state(case):
    pb, ocp, x0, x, u = case
    residual = ocp.stage_cost.terminal_row.__self__
    SQPSolver(ocp, SQPOptions(max_iterations=10)).set_up_at(x0, x, u)  # consumed there
    assert residual._terminal is None
    r, rx, _ = residual(x[-1:], residual.terminal_input()[None, :], None)
    m = residual._terminal_size
    residual.remember_terminal(x[-1], 2.0 * r[0], rx[0])  # a row marked as remembered
    other = x[-1] + 1e-3
    xi, _ = residual.terminal_error(other)  # another state: evaluated, not the memo
    np.testing.assert_allclose(xi, residual(other[None, :], residual._u_hold, None)[0][0, :m])
    assert residual._terminal is None
    residual.remember_terminal(x[-1], 2.0 * r[0], rx[0])
    np.testing.assert_array_equal(residual.terminal_error(x[-1])[0], 2.0 * r[0, :m])
    np.testing.assert_allclose(residual.terminal_error(x[-1])[0], r[0, :m])  # read once


def test_without_a_terminal_set_the_stage_call_has_no_terminal_row():
    ocp, _ = mpfc_ocp(arm.problem(arm.Config()))
    assert not any(isinstance(ts, (TerminalEquality, TerminalEllipsoid))
                   for ts in ocp.terminal_sets)
    assert ocp.stage_cost.terminal_input is None and ocp.stage_cost.terminal_row is None


def test_terminal_input_and_row_go_together():
    from drake_mpfc.ocp.problem import ResidualCost

    with pytest.raises(ValueError, match="go together"):
        ResidualCost(lambda x, u, p: None, 1, [[1.0]], terminal_input=lambda: np.zeros(1))
