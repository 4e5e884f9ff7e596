"""State-space MPFC of the car (5.1.4): what Theorem 5.1 and Corollary 5.1 say must hold."""

import numpy as np
import pytest

from drake_mpfc.bounds import Box
from drake_mpfc.cli.overrides import apply_overrides
from drake_mpfc.plants.car import CarModel
from drake_mpfc.plants.symbolic import SymbolicPlantModel
from drake_mpfc.problems import MPFCProblem, ZeroTerminalConstraint
from drake_mpfc.scenarios import car_mpfc as car
from drake_mpfc.scenarios.base import simulate
from drake_mpfc.thesis.car import car_path
from drake_mpfc.timing import FirstOrderTimingLaw

DURATION = 14.0


def closed_loop(**overrides):
    config = car.Config(**{"duration": DURATION, **overrides})
    h = car.build(config)
    sim = simulate(h.diagram, None, config.duration, progress=False)
    from drake_mpfc.scenarios.path_following import collect_logs, path_following_metrics

    logs = collect_logs(h.loop, sim.get_context())
    return h, logs, path_following_metrics("car_mpfc", h.loop.controller, logs)


@pytest.fixture(scope="module")
def e1():
    return closed_loop(end_penalty=car.CarEndPenalty.E1)


@pytest.fixture(scope="module")
def e2():
    return closed_loop(end_penalty=car.CarEndPenalty.E2, duration=20.0)  # E2 crawls near θ = 0


def check_theorem_5_1(h, logs, metrics, end_tolerance=2e-3):
    path = car_path()
    th = logs["z"][:, 0]
    e = np.linalg.norm(logs["x"] - path(np.clip(th, -30, 0)), axis=1)
    # path convergence: once converged (last quarter of the run) below 1e-3
    assert np.max(e[int(0.75 * len(e)):]) < 1e-3
    # forward motion: θ' = -λθ + v > 0 for θ < 0, θ -> 0
    theta_dot = 1e-3 * -th + logs["v"][:, 0]
    assert np.all(theta_dot[th < -1e-9] > 0)
    # θ <= 0 to the SQP's constraint tolerance (1e-7): a prediction accepted with a
    # dynamics defect of that size and v > 0 held for δ can carry θ a few 1e-8 past 0
    assert -end_tolerance < th[-1] <= 1e-7
    # the car stops at p(0)
    speed = np.linalg.norm(path.derivatives(0.0, 1)[1, :2])  # |p'(0)| ~ 3
    assert np.linalg.norm(logs["x"][-1, :2] - path(0.0)[:2]) < 1.1 * speed * end_tolerance
    assert logs["u"][-1, 0] < 5e-3
    # input constraints exactly, at every sample
    u, v = logs["sample_u"], logs["sample_v"][:, 0]
    assert np.all((u[:, 0] >= 0) & (u[:, 0] <= 6) & (np.abs(u[:, 1]) <= 0.63))
    assert np.all((v >= 0) & (v <= 6))
    # the zero-path terminal constraint holds for every accepted prediction
    for xN in h.loop.decisions.column("x_end"):
        assert np.linalg.norm(xN[:3] - path(np.clip(xN[3], -30, 0))) < 1e-6
    assert metrics["solver"]["failures"] == 0 and metrics["solver"]["fallbacks"] == 0


def test_thesis_initial_condition_e1(e1):
    check_theorem_5_1(*e1)


def test_thesis_initial_condition_e2(e2):
    check_theorem_5_1(*e2)


@pytest.mark.parametrize("x0", [(-30.0, 3.0, -0.5), (-20.0, -2.0, 0.8), (-15.0, 2.0, -1.0)])
def test_other_initial_conditions(x0):
    """Off the path by 2-3 m with the heading off by 0.5-1 rad; θ(0) from (5.7)."""
    check_theorem_5_1(*closed_loop(x0=x0, theta0=None))


def test_far_start_facing_away_with_multistart():
    """5 m off the path facing away from it: the cold start's SQP leaves the car at rest
    for good (tests/controllers/test_mpfc.py); the multistart turns it. The terminal
    set is out of reach in T_p at first (least-violation plans, flagged as fallbacks);
    then Theorem 5.1's convergence and forward motion, and the path's end."""
    h, logs, metrics = closed_loop(x0=(-20.0, 5.0, 1.5), theta0=None, multistart=True,
                                   duration=12.0)
    path, th, t = car_path(), logs["z"][:, 0], logs["t"]
    e = np.linalg.norm(logs["x"] - path(np.clip(th, -30, 0)), axis=1)
    assert np.max(e[t >= 9.0]) < 1e-3
    assert np.max(np.abs(logs["x"][:, 2] - 1.5)) > np.pi / 2  # it turned round
    assert np.all(1e-3 * -th[th < -1e-9] + logs["v"][th < -1e-9, 0] > 0)
    u, v = logs["sample_u"], logs["sample_v"][:, 0]
    assert np.all((u[:, 0] >= 0) & (u[:, 0] <= 6) & (np.abs(u[:, 1]) <= 0.63))
    assert np.all((v >= 0) & (v <= 6))
    fallback = logs["fallback"].astype(bool)
    assert 0 < fallback.sum() == metrics["solver"]["fallbacks"]
    assert np.all(logs["sample_t"][fallback] < 1.0)
    assert metrics["path_end_time"] is not None


def test_e2_advances_faster_first_and_crawls_near_the_end(e1, e2):
    """The trade-off of Fig. 5.5: θ(t) of the two closed loops at fixed times."""
    def theta_at(run, t):
        logs = run[1]
        return np.interp(t, logs["t"], logs["z"][:, 0])

    assert theta_at(e2, 2.0) > theta_at(e1, 2.0)
    for t in (6.0, 8.0, 10.0):
        assert theta_at(e2, t) < theta_at(e1, t)


@pytest.mark.parametrize("which", ["e1", "e2"])
def test_value_function_decreases_between_samples(which, request):
    """Proof of Theorem 5.1: V(t_k+1) <= V(t_k) - int_0^δ F, up to solver tolerance."""
    h, logs, _ = request.getfixturevalue(which)
    ctrl = h.loop.controller
    cost = ctrl.ocp.stage_cost
    log = h.loop.decisions
    V = log.column("objective")
    w0 = np.concatenate([log.column("u"), log.column("v")], axis=1)
    F0 = np.array([ctrl.ocp.step * float(r @ cost.weights @ r) for r in
                   (cost.residual(x[None], w[None], None)[0][0]
                    for x, w in zip(log.column("x0"), w0))])
    assert np.all(np.diff(V) + F0[:-1] <= 1e-9 * V[0])


def test_without_terminal_constraint_the_car_still_follows():
    h, logs, metrics = closed_loop(terminal=car.Terminal.NONE, duration=10.0)
    assert metrics["solver"]["failures"] == 0
    assert metrics["final_path_error"] < 1e-2
    assert metrics["min_theta_dot"] > 0


def test_rti_mode_follows_the_path():
    h, logs, metrics = closed_loop(mode=car.Mode.RTI)
    assert metrics["solver"]["failures"] == 0
    assert metrics["final_path_error"] < 1e-3
    assert metrics["path_end_time"] is not None


def problem_kwargs(**overrides):
    kw = dict(plant=CarModel(), path=car_path(), timing=FirstOrderTimingLaw(1e-3),
              Q=np.diag([8e4, 8e5, 8e4, 0.5]), R=np.diag([10.0, 10.0, 1.0]), horizon=1.0,
              intervals=20, u_offset=[0.0, -0.0288], v_bounds=(0.0, 6.0),
              terminal=ZeroTerminalConstraint())
    kw.update(overrides)
    return kw


def test_timing_law_violating_assumption_5_2_is_refused():
    with pytest.raises(ValueError, match="Assumption 5.2"):
        MPFCProblem(**problem_kwargs(timing=FirstOrderTimingLaw(-1e-3)))


def test_path_outside_the_state_constraints_is_refused():
    boxed = CarModel()
    boxed.state_bounds = Box([-np.inf, -1.0, -np.inf], [np.inf, 1.0, np.inf])  # |x2| <= 1
    with pytest.raises(ValueError, match="Assumption 5.1.*θ ="):
        MPFCProblem(**problem_kwargs(plant=boxed))


def test_non_positive_definite_q_hat_is_refused():
    with pytest.raises(ValueError, match="positive"):
        MPFCProblem(**problem_kwargs(Q=np.diag([8e4, 8e5, 8e4, 0.0])))
    with pytest.raises(ValueError, match="positive semidefinite"):
        MPFCProblem(**problem_kwargs(Q=np.diag([8e4, -1.0, 8e4, 0.5])))


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="theta0"):
        car.Config(theta0=5.0)
    with pytest.raises(ValueError, match="x0"):
        car.Config(x0=(0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="multistart"):
        car.Config(multistart=1)


def assert_same_closed_loop(a, b, atol):
    """Two closed loops (h, logs, metrics) alike to ``atol``: states, θ, inputs, metrics."""
    (_, logs_a, m_a), (_, logs_b, m_b) = a, b
    for key in ("x", "z", "sample_u", "sample_v"):
        np.testing.assert_allclose(logs_b[key], logs_a[key], rtol=0, atol=atol, err_msg=key)
    for key in ("final_path_error", "theta_final", "min_theta_dot", "max_input_violation"):
        assert m_b[key] == pytest.approx(m_a[key], abs=atol), key
    assert m_a["solver"]["failures"] == m_b["solver"]["failures"] == 0


def test_symbolic_prediction_model_gives_the_same_closed_loop():
    """(5.13) as a `SymbolicPlantModel` (generated Jacobians) in the OCP: the closed loop
    of `CarModel`'s, to the solver's tolerance, over the first 2 s (the car turning onto
    the path, where the OCPs are hardest)."""
    hand = closed_loop(duration=2.0)
    sym = closed_loop(duration=2.0, model="symbolic")
    assert isinstance(sym[0].loop.controller.problem.plant, SymbolicPlantModel)
    assert type(hand[0].loop.controller.problem.plant) is CarModel
    assert_same_closed_loop(hand, sym, 1e-6)


def test_the_prediction_model_is_validated_and_set_from_the_command_line():
    assert apply_overrides(car.Config(), ["model=symbolic"]).model == "symbolic"
    with pytest.raises(ValueError, match="model must be one of 'hand_written', 'symbolic', "
                                         "got 'casadi'"):
        car.Config(model="casadi")
