"""Output MPFC of the robot (5.2.2) in closed loop with the URDF MultibodyPlant.

What the theory says must hold: path convergence e -> 0, forward motion θ' >= 0,
θ -> 0 with the arm at rest at p(0), torque bounds at every sample, joint-speed
bounds at the nodes and (within 1e-2 rad/s) in the simulated plant, no failed solve
including at the end of the path; the real-time iteration reaches the end of the
path at the same time as the converged SQP.
"""

import numpy as np
import pytest

from drake_mpfc.cli.overrides import apply_overrides
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.plants.two_link_arm import TwoLinkArmModel
from drake_mpfc.scenarios import robot_mpfc as robot
from drake_mpfc.thesis.robot import robot_path

SPEED_LIMIT = 1.5 * np.pi


def end_time(logs, level=-0.01):
    k = np.flatnonzero(logs["z"][:, 0] > level)
    return logs["t"][k[0]] if k.size else np.inf


def check_closed_loop(result):
    logs, m = result.logs, result.metrics
    # torque and virtual-input bounds at every sample (hard constraints of the QP)
    assert np.all(np.abs(logs["sample_u"]) <= 4000.0 + 1e-6)
    assert np.all(np.abs(logs["sample_v"]) <= 50.0 + 1e-6)
    # joint speeds: in the simulated plant within 1e-2 rad/s of the bound
    assert np.max(np.abs(logs["x"][:, 2:])) <= SPEED_LIMIT + 1e-2
    # forward motion and the end of the path
    theta, theta_dot = logs["z"][:, 0], logs["z"][:, 1]
    assert theta_dot.min() >= -1e-9
    assert np.all(np.diff(theta) >= -1e-12)
    assert theta.max() <= 1e-9  # Z holds: the path parameter never passes its end
    assert abs(theta[-1]) < 1e-3 and abs(theta_dot[-1]) < 1e-3
    # the arm at rest at p(0)
    q_end = logs["x"][-1, :2] + logs["branch_offset"][:2]
    np.testing.assert_allclose(q_end, robot_path()(0.0), atol=2e-3)
    assert np.max(np.abs(logs["x"][-1, 2:])) < 1e-2
    # path convergence: small error over the last second
    assert m["final_path_error"] < 2e-3
    # no failed solve, no fallback, anywhere (end of the path included)
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0


@pytest.fixture(scope="module")
def rti_thesis():
    return robot.run(robot.Config(mode=robot.Mode.RTI, meshcat=False), progress=False)


def test_thesis_initial_condition_real_time_iteration(rti_thesis):
    check_closed_loop(rti_thesis)
    # the controller moved q2 = 2.43 to the branch nearest the path (errata)
    assert rti_thesis.logs["branch_offset"][1] == pytest.approx(-2 * np.pi)


def test_sqp_held_to_a_time_limit_keeps_the_closed_loop(rti_thesis):
    """An SQP whose budget (1 ns) holds no iteration: each sample after the first stops
    after one (its QP, the line search's step) with `SQPStatus.TIME_LIMIT`, and the loop
    is a real-time iteration with a line search: every closed-loop check holds, the path's
    end comes when the real-time iteration's does, and metrics.json counts the samples."""
    limited = robot.run(robot.Config(meshcat=False, time_limit=1e-9), progress=False)
    check_closed_loop(limited)
    assert end_time(limited.logs) == pytest.approx(end_time(rti_thesis.logs), abs=0.011)
    s, iterations = limited.metrics["solver"], limited.logs["iterations"]
    assert s["time_limited"] == int(limited.logs["time_limited"].sum()) > 0.9 * s["samples"]
    assert s["time_limited"] + s["converged"] == s["samples"]  # (and the first converged)
    assert limited.logs["converged"][0] and np.all(iterations[1:] <= 1)
    # (how many samples overran δ is the machine's; the count covers the samples after the first)
    assert isinstance(s["deadline_misses"], int) and 0 <= s["deadline_misses"] < s["samples"]


def test_condensed_real_time_iteration_gives_the_same_closed_loop(rti_thesis):
    """Partial condensing (blocks of 3 intervals) changes what Clarabel solves, not the
    answer: every closed-loop check holds and the loop stays on the sparse QP's to
    within the feedback QP's tolerance."""
    cond = robot.run(robot.Config(mode=robot.Mode.RTI, meshcat=False, condensing=3),
                     progress=False)
    check_closed_loop(cond)
    assert end_time(cond.logs) == pytest.approx(end_time(rti_thesis.logs), abs=0.011)
    np.testing.assert_allclose(cond.logs["z"], rti_thesis.logs["z"], atol=1e-3)
    np.testing.assert_allclose(cond.logs["x"][:, :2], rti_thesis.logs["x"][:, :2], atol=1e-3)
    with pytest.raises(ValueError, match="condensing must be a positive integer"):
        robot.Config(condensing=0)


def test_active_set_warm_start_gives_the_same_closed_loop(rti_thesis):
    """Each QP first solved on the last one's active set (`SQPOptions.active_set`), on the
    condensed program of blocks of 3: every closed-loop check holds, the path's end
    comes with the interior point's, the loop stays on it to within the feedback QP's
    tolerance, and most guesses hold."""
    result = robot.run(robot.Config(mode=robot.Mode.RTI, meshcat=False, condensing=3,
                                    active_set=True), progress=False)
    check_closed_loop(result)
    assert end_time(result.logs) == pytest.approx(end_time(rti_thesis.logs), abs=0.011)
    np.testing.assert_allclose(result.logs["z"], rti_thesis.logs["z"], atol=1e-3)
    ctrl, = [s for s in result.diagram.GetSystems() if isinstance(s, MPFC)]
    guesses, solver = ctrl.solver.qp.active_set, result.metrics["solver"]
    assert (solver["qp_guesses_tried"], solver["qp_guesses_held"]) == (guesses.tried,
                                                                       guesses.held)
    assert guesses.held > 0.8 * guesses.tried > 0.8 * 0.9 * solver["samples"]
    assert rti_thesis.metrics["solver"]["qp_guesses_tried"] == 0  # (without the option)


@pytest.mark.slow
def test_thesis_initial_condition_converged_sqp_and_rti_agree(rti_thesis):
    """The converged SQP each sample and the real-time iteration reach the end together,
    and the converged closed loop passes every check, the end of the path included (the
    OCP grid fixed in time keeps the previous plan feasible as θ stops at 0)."""
    sqp = robot.run(robot.Config(mode=robot.Mode.SQP, meshcat=False), progress=False)
    t_sqp, t_rti = end_time(sqp.logs), end_time(rti_thesis.logs)
    assert np.isfinite(t_sqp)
    assert abs(t_rti - t_sqp) <= 0.1 * t_sqp
    check_closed_loop(sqp)


@pytest.mark.parametrize("x0", [(-4.5, -2.0, 0.0, 0.0), (-6.5, -5.0, 0.0, 0.0)])
def test_other_initial_conditions_converge(x0):
    result = robot.run(robot.Config(x0=x0, mode=robot.Mode.RTI, meshcat=False),
                       progress=False)
    check_closed_loop(result)


def test_velocity_assignment_holds_the_speed_and_stops_at_the_end():
    """`speed_reference` (Faulwasser and Findeisen 2016): from rest on the path near its
    end the joints move along it at 3 rad/s (within 2 %, 0.5 % on average; the real-time
    iteration's sawtooth within δ), then brake (the reference comes to
    rest at θ = 0) and stop at p(0), every check of the thesis's closed loop held."""
    q = robot_path()(-1.2)
    result = robot.run(robot.Config(x0=(*q, 0.0, 0.0), theta0=-1.2, speed_reference=3.0,
                                    mode=robot.Mode.RTI, meshcat=False, duration=2.0),
                       progress=False)
    logs = result.logs
    t, theta, theta_dot = logs["t"], logs["z"][:, 0], logs["z"][:, 1]
    speed = np.linalg.norm(robot_path().derivatives(np.minimum(theta, 0.0), 1)[1],
                           axis=-1) * theta_dot
    window = (t > 0.25) & (t < 0.4)
    np.testing.assert_allclose(speed[window], 3.0, rtol=2e-2)
    assert abs(speed[window].mean() - 3.0) < 3e-2
    check_closed_loop(result)


def test_a_bad_speed_reference_is_refused():
    for value in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="speed_reference"):
            robot.Config(speed_reference=value)


def test_branch_choice_does_not_depend_on_the_measured_branch():
    ctrl = robot.controller(robot.Config())
    literal = ctrl.solve([-5.86, 2.43, 0, 0], [-5.3, 0.0])
    wrapped = ctrl.solve([-5.86, 2.43 - 2 * np.pi, 0, 0], [-5.3, 0.0])
    assert literal.status.success and wrapped.status.success
    np.testing.assert_allclose(literal.u, wrapped.u, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(literal.x_pred[:, 1] + literal.memory["offset"][1] * 0,
                               wrapped.x_pred[:, 1], atol=1e-6)


@pytest.mark.parametrize("signs", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_hard_speed_bounds_recover_the_overshoot_between_samples(signs):
    """The joint-speed bounds are hard at the nodes (with a 1e-2 rad/s margin). A plant
    that overshoots them between samples by up to 1e-2 rad/s is brought back within
    the tightened bound at the first node, even on the shortest first interval (δ)."""
    config = robot.Config()
    ctrl = robot.controller(config)
    speed = (SPEED_LIMIT + 1e-2) * np.array(signs)
    x = np.r_[robot_path()(-5.3) + [0.0, 0.0], speed]
    xa0 = np.r_[x, -5.3, 0.5]
    steps, _ = ctrl.grid(0.020, 0.0)
    assert steps[0] == pytest.approx(config.period)
    xg, ug = ctrl._cold_start(xa0, steps)
    sol = ctrl.solver.solve(xa0, xg, ug, steps=steps, max_iterations=50)
    assert sol.success, sol.status
    assert np.abs(sol.x[1:, 2:4]).max() <= SPEED_LIMIT - config.speed_margin + 1e-9


def test_a_speed_out_of_reach_is_a_reported_failure():
    # 0.8 rad/s above the bound cannot be undone within one 25 ms interval: the QP is
    # infeasible, which the controller reports and answers with its fallback.
    ctrl = robot.controller(robot.Config(mode=robot.Mode.RTI))
    d = ctrl.solve([-5.86, 2.43, SPEED_LIMIT + 0.8, 0.0], [-5.3, 0.0])
    assert not d.status.success and d.status.fallback
    assert "qp_infeasible" in d.status.message
    assert np.all(np.abs(d.u) <= 4000.0)


def test_config_rejects_an_initial_speed_beyond_the_bound():
    with pytest.raises(ValueError, match="joint speeds"):
        robot.Config(x0=(-5.86, 2.43, 5.0, 0.0))


def test_symbolic_prediction_model_gives_the_same_closed_loop():
    """(5.21) as a `SymbolicPlantModel` (generated Jacobians) in the OCP: over the first
    0.3 s (60 samples, the arm accelerating onto the path) the closed loop of
    `TwoLinkArmModel`'s to the SQP's tolerance: the converged iterates of two models equal
    to round-off may differ within it (states by ~1e-7, torques by ~1e-6 of their bound)."""
    runs = [robot.run(robot.Config(meshcat=False, model=m, duration=0.3), progress=False)
            for m in ("hand_written", "symbolic")]
    plants = [type(r.diagram.GetSubsystemByName("mpfc").problem.plant) for r in runs]
    assert plants == [TwoLinkArmModel, SymbolicPlantModel]
    hand, sym = (r.logs for r in runs)
    for key, atol in (("x", 1e-6), ("z", 1e-6), ("sample_u", 1e-5 * 4000.0),
                      ("sample_v", 1e-5 * 50.0)):
        np.testing.assert_allclose(sym[key], hand[key], rtol=0, atol=atol, err_msg=key)
    m_hand, m_sym = (r.metrics for r in runs)
    for key in ("final_path_error", "theta_final", "min_theta_dot", "max_joint_speed"):
        assert m_sym[key] == pytest.approx(m_hand[key], abs=1e-6), key
    assert m_hand["solver"]["failures"] == m_sym["solver"]["failures"] == 0
    assert m_hand["solver"]["fallbacks"] == m_sym["solver"]["fallbacks"] == 0


def test_the_prediction_model_is_validated_and_set_from_the_command_line():
    assert apply_overrides(robot.Config(), ["model=symbolic"]).model == "symbolic"
    with pytest.raises(ValueError, match="model must be one of 'hand_written', 'symbolic'"):
        robot.Config(model="Symbolic")
