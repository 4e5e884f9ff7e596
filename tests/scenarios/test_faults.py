"""Nothing inside a simulation ends the process; a bounded decision log; input checks; faults.

- Non-finite QP data is a typed SQP outcome (NON_FINITE) the controllers turn into a
  reported fallback; any exception of a solve (also SystemExit, how a failed check in
  Drake arrives) is a fallback too; the CSTR's hot starts, which ended the process with
  Drake's ``beq.allFinite()``, run to their end.
- A plant whose derivative or state becomes non-finite stops the simulation at once with
  a one-line `SimulationError`.
- The decision log holds fixed-size rows per sample.
- Bad ``--set`` values and an unwritable ``--out``: one line, exit status 2.
- The fault systems between plant and controller: seeded noise, bias, delay.
"""

import json
import sys
import tracemalloc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, ZeroOrderHold

from drake_mpfc import cli
from drake_mpfc.controllers.base import Decision
from drake_mpfc.controllers.decision_log import DecisionLogger
from drake_mpfc.controllers.mpfc import MPFC
from drake_mpfc.controllers.status import SolverStatus
from drake_mpfc.ocp.sqp import SQPOptions, SQPStatus
from drake_mpfc.plants.base import PlantModel, PlantSystem
from drake_mpfc.plants.car import CarModel
from drake_mpfc.scenarios import SCENARIOS, car_mpfc, cstr_tracking
from drake_mpfc.scenarios.base import Result, SimulationError, simulate
from drake_mpfc.scenarios.path_following import InputBias, InputDelay, MeasurementNoise

# --------------------------------------------------------------------------- non-finite

class NaNCar(CarModel):
    """The car's model, NaN for x1 > -29.5 (a user model undefined in a region)."""

    def f(self, x, u):
        out = super().f(x, u)
        return np.where(np.asarray(x)[..., :1] > -29.5, np.nan, out)

    def jacobians(self, x, u):
        A, B = super().jacobians(x, u)
        bad = (np.asarray(x)[..., 0] > -29.5)[..., None, None]
        return np.where(bad, np.nan, A), np.where(bad, np.nan, B)


def nan_car_controller():
    pb = car_mpfc.problem(car_mpfc.Config())
    from dataclasses import replace
    return MPFC(replace(pb, plant=NaNCar()), 0.05, SQPOptions(max_iterations=20))


def test_a_model_returning_nan_is_a_non_finite_outcome_and_a_reported_fallback():
    ctrl = nan_car_controller()
    x, z = np.array([-30.0, 1.0, 0.0]), np.array([-30.0])
    # the SQP itself: a typed outcome, nothing handed to Drake
    sol = ctrl.solver.solve(np.r_[x, z], max_iterations=5)
    assert sol.status is SQPStatus.NON_FINITE and "non-finite" in sol.message
    # the controller: a fallback that says why, finite inputs
    d = ctrl.solve(x, z)
    assert d.status.fallback and not d.status.success
    assert "non-finite" in d.status.message or "finite" in d.status.message
    assert np.all(np.isfinite(d.u)) and np.all(np.isfinite(d.v))


class Raising(MPFC):
    error: BaseException = SystemExit("Failure at constraint.h:786 in UpdateCoefficients():\n"
                                      "condition 'beq.allFinite()' failed.")

    def _solve(self, t, x, z, previous):
        raise self.error


@pytest.mark.parametrize("error", [SystemExit("Failure in Drake:\ncondition failed"),
                                   KeyError("missing"), IndexError("index")])
def test_any_exception_of_a_solve_is_a_fallback_with_its_message(error):
    pb = car_mpfc.problem(car_mpfc.Config())
    ctrl = Raising(pb, 0.05)
    ctrl.error = error
    d = ctrl.solve(np.array([-30.0, 1.0, 0.0]), np.array([-30.0]))
    assert d.status.fallback
    assert type(error).__name__ in d.status.message and "\n" not in d.status.message


def test_keyboard_interrupt_passes_through():
    ctrl = Raising(car_mpfc.problem(car_mpfc.Config()), 0.05)
    ctrl.error = KeyboardInterrupt()
    with pytest.raises(KeyboardInterrupt):
        ctrl.solve(np.array([-30.0, 1.0, 0.0]), np.array([-30.0]))


HOT_STARTS = ((0.545, 368.6), (0.6, 366.0), (0.9, 370.0), (0.7, 368.0))


@pytest.mark.parametrize("x0", HOT_STARTS[:2])
def test_cstr_hot_starts_run_to_their_end_with_failures_as_fallbacks(x0):
    """These starts ended the process (Drake's beq.allFinite() check) before."""
    config = cstr_tracking.Config(initial_states=(x0,))
    loop = cstr_tracking.simulate_loop(config, x0, cstr_tracking.Controller.NMPC, 0.2)
    n = loop["sample_t"].size
    assert n == 20 and loop["t"][-1] == pytest.approx(0.2)
    assert np.all(np.isfinite(loop["u"]))
    summary = cstr_tracking.solver_metrics(loop)
    assert summary["samples"] == n and summary["fallbacks"] == int(loop["fallback"].sum())
    assert summary["fallbacks"] > 0  # the solves that failed are counted, not fatal


# --------------------------------------------------------------------------- plant NaN

class Blowup(PlantModel):
    """x' = 1 for x < 0.5, NaN beyond (a model undefined in a region)."""

    nx, nu, ny = 1, 1, 1
    state_names, input_names = ("x",), ("u",)

    def f(self, x, u):
        x, u = self.broadcast(x, u)
        return np.where(x < 0.5, 1.0, np.nan)


def blowup_diagram():
    b = DiagramBuilder()
    plant = b.AddNamedSystem("blowup", PlantSystem(Blowup()))
    src = b.AddSystem(ConstantVectorSource([0.0]))
    b.Connect(src.get_output_port(), plant.get_control_input_port())
    log = LogVectorOutput(plant.get_state_output_port(), b, 0.01)
    return b.Build(), log


def test_a_plant_whose_derivative_becomes_nan_stops_the_run_at_once():
    diagram, log = blowup_diagram()
    sim = Simulator(diagram)
    with pytest.raises(SimulationError) as info:
        simulate(diagram, sim, 2.0, progress=False)
    message = str(info.value)
    assert "\n" not in message and "blowup" in message and "non-finite derivative" in message
    assert 0.49 < info.value.t < 0.6
    # the loggers hold the run up to the failure
    assert log.FindLog(sim.get_context()).sample_times()[-1] <= info.value.t


def test_a_non_finite_state_stops_the_run():
    diagram, _ = blowup_diagram()
    context = diagram.CreateDefaultContext()
    context.SetContinuousState([np.nan])
    with pytest.raises(SimulationError, match="non-finite"):
        simulate(diagram, context, 1.0, progress=False)


# --------------------------------------------------------------------------- memory

def decision(k: int, n: int = 30, nx: int = 6, nu: int = 3) -> Decision:
    """A decision with a solution attached, like the robot's (N = 30, six states)."""
    from drake_mpfc.ocp.sqp import OCPSolution

    x, u = np.full((n + 1, nx), float(k)), np.full((n, nu), 1.0)
    sol = OCPSolution(x=x, u=u, status=SQPStatus.CONVERGED, iterations=2, objective=1.0,
                      kkt_residual=0.0, stationarity=0.0, constraint_violation=0.0,
                      soft_violation=0.0, step_norm=0.0, solve_time=1e-3, qp_time=1e-3,
                      qp_iterations=10, multipliers={"dynamics": np.zeros((n, nx))},
                      history=[{"objective": 1.0, "step": 0.0}] * 2)
    return Decision(t=0.005 * k, u=u[0, :2], v=u[0, 2:], x_pred=x, u_pred=u, step=0.025,
                    status=SolverStatus.of(sol), solution=sol, memory={"offset": np.zeros(4)})


def test_decision_log_holds_fixed_size_rows_per_sample():
    log = DecisionLogger(0.005)
    for k in range(1000):
        log.record(decision(k))
    per_row = log.nbytes / 1024  # capacity 1024 rows
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for k in range(1000, 2048):
            log.record(decision(k))
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert len(log) == 2048 and log.nbytes == 2048 * per_row
    # one row: t, u (2), v (1), x0 and x_end (6 each), six scalars: about 150 bytes; a
    # Decision with its solution held whole is over 6 kB
    assert per_row < 200
    assert grown / 1048 < 2.5 * per_row + 64
    assert log.last.t == pytest.approx(0.005 * 2047) and log.last.solution is not None
    assert log.column("x_end")[5, 0] == 5.0 and log.column("iterations").dtype.kind == "i"


def test_decision_log_predictions_and_reducers_are_rows_too():
    log = DecisionLogger(0.005, predictions=True,
                         reducers={"x_max": lambda d: d.x_pred.max()})
    for k in range(3):
        log.record(decision(k))
    log.record(decision(1))  # not later: ignored
    assert log.column("x_pred").shape == (3, 31, 6)
    assert log.column("x_max").tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(KeyError, match="recorded"):
        log.column("nope")


# --------------------------------------------------------------------------- input checks

@pytest.mark.parametrize("scenario, assignment, message", [
    ("car_mpfc", "period=0", "period must be positive"),
    ("car_mpfc", "horizon=0.01", "shorter than the period"),
    ("car_mpfc", "intervals=0", "intervals must be a positive integer"),
    ("car_mpfc", "lam=-1", "lam"),
    ("robot_mpfc", "terminal_radius=-1", "terminal_radius must be positive"),
    ("car_mpfc", "measurement_noise=[0.01]", "measurement_noise must have 3 entries"),
    ("car_mpfc", "input_bias=[0, NaN]", "input_bias"),
    ("ship_mpfc", "measurement_noise=[-1, 0, 0, 0]", "measurement_noise must be >= 0"),
    ("robot_mpfc", "time_limit=0", "time_limit must be positive"),
    ("car_mpfc", "time_limit=NaN", "time_limit must be positive"),
    ("cstr_tracking", "time_limit=-0.01", "time_limit must be positive"),
    ("robot_mpfc", "active_set=2", "expected bool"),
    ("car_mpfc", "active_set=null", "expected bool"),
])
def test_bad_set_values_are_one_line_errors_with_status_2(scenario, assignment, message,
                                                          tmp_path, capsys):
    assert cli.main(["run", scenario, "--set", assignment, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.fixture
def fake(monkeypatch):
    from tests.test_cli import make_fake_scenario

    module = make_fake_scenario([])
    monkeypatch.setitem(sys.modules, "fake_cli_scenario", module)
    monkeypatch.setitem(SCENARIOS, "fake", "fake_cli_scenario")
    return module


def test_unwritable_out_is_a_usage_error(fake, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["run", "fake", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert "cannot write to --out" in err and err.count("\n") == 1


def test_a_stopped_simulation_writes_its_metrics_and_exits_1(fake, tmp_path, capsys):
    def run(config, out_dir=None, duration=None, progress=True):
        return Result({"sim_time": 0.5, "error": "simulation stopped: non-finite state\n"
                       "at t = 0.5"}, {"t": np.zeros(2)})

    fake.run = run
    assert cli.main(["run", "fake", "--out", str(tmp_path)]) == 1
    assert json.loads((tmp_path / "metrics.json").read_text())["sim_time"] == 0.5
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "non-finite state at t = 0.5" in err


def test_a_simulation_error_is_one_line_and_status_1(fake, tmp_path, capsys):
    def run(config, out_dir=None, duration=None, progress=True):
        raise SimulationError("simulation stopped:\nnon-finite state", 0.1)

    fake.run = run
    assert cli.main(["run", "fake", "--out", str(tmp_path)]) == 1
    assert capsys.readouterr().err.count("\n") == 1


# --------------------------------------------------------------------------- faults

def fault_diagram(system, h=0.05, duration=0.5):
    """A staircase u(t) = k on [k h, (k+1) h) through ``system``, logged every h/2."""
    from pydrake.systems.primitives import Integrator

    b = DiagramBuilder()
    one = b.AddSystem(ConstantVectorSource([1.0 / h]))
    ramp = b.AddSystem(Integrator(1))
    hold = b.AddSystem(ZeroOrderHold(h, 1))
    b.Connect(one.get_output_port(), ramp.get_input_port())
    b.Connect(ramp.get_output_port(), hold.get_input_port())
    sys_ = b.AddSystem(system)
    b.Connect(hold.get_output_port(), sys_.get_input_port())
    log = LogVectorOutput(sys_.get_output_port(), b, h / 2)
    diagram = b.Build()
    sim = simulate(diagram, None, duration, progress=False)
    data = log.FindLog(sim.get_context())
    return data.sample_times(), data.data()[0]


def test_input_delay_applies_each_piece_one_period_later():
    t, y = fault_diagram(InputDelay([-1.0], 0.05, 2))  # δ = 2 pieces of 0.05
    mid = slice(1, None, 2)  # the middle of each piece (its ends are ambiguous in a log)
    k = np.round(t[mid] / 0.05 - 0.5)
    np.testing.assert_allclose(y[mid], np.where(k >= 2, k - 2, -1.0), atol=1e-9)


def test_input_bias_adds_a_constant():
    t, y = fault_diagram(InputBias([0.25]))
    mid = slice(1, None, 2)
    np.testing.assert_allclose(y[mid] - np.round(t[mid] / 0.05 - 0.5), 0.25, atol=1e-9)


def test_measurement_noise_is_seeded_and_drawn_per_sample():
    noise = MeasurementNoise([0.1, 0.0, 2.0], 0.05, seed=3)
    w = np.array([noise.noise(0.05 * k) for k in range(400)])
    assert np.all(w[:, 1] == 0)
    np.testing.assert_allclose(w.std(axis=0), [0.1, 0.0, 2.0], rtol=0.15)
    assert np.array_equal(w[7], noise.noise(0.05 * 7 + 0.01))  # constant on [t_k, t_k+1)
    again = MeasurementNoise([0.1, 0.0, 2.0], 0.05, seed=3)
    assert np.array_equal(again.noise(0.35), w[7])
    assert not np.array_equal(MeasurementNoise([0.1, 0.0, 2.0], 0.05, seed=4).noise(0.35),
                              w[7])


CAR_NOISE, CAR_BIAS = (0.01, 0.01, 0.002), (0.0, 0.02)


def test_car_under_noise_and_steering_bias_never_fails_a_solve_across_the_path_end(
        documented_metrics):
    """1 cm and 0.002 rad of noise on the measured state, 0.02 rad of steering bias, from
    θ = -0.5 on the path: θ reaches the end (2.2 s) and stays inside the domain, and no
    solve fails, before or after the end. At the end the OCP is the set point p(θ1)
    without the terminal equality, θ <= θ1 hard (`MPFC`); with the terminal equality
    the full run (20 s) had 78 fallbacks after the end, from t = 9 s on."""
    x0 = tuple(car_mpfc.car_path()(-0.5).tolist())
    config = car_mpfc.Config(x0=x0, theta0=-0.5, measurement_noise=CAR_NOISE,
                             input_bias=CAR_BIAS, duration=2.6)
    result = car_mpfc.run(config, progress=False)
    m, logs = result.metrics, result.logs
    documented_metrics(car_mpfc, m)
    assert m["sim_time"] == pytest.approx(2.6) and "error" not in m
    assert np.max(logs["z"][:, 0]) <= 1e-6 * 30
    assert m["path_end_time"] is not None
    at_end = logs["sample_z"][:, 0] >= -1e-6 * 30
    assert at_end.sum() >= 5  # samples solved at the end, not only its approach
    assert m["solver"]["failures"] == 0 and not np.any(logs["fallback"])
    # solved at the end: with the terminal equality every one of them ran into the
    # iteration limit (50 iterations, 1.2 s median); a KKT point reached slowly at rest
    # (linear convergence, u1 = 0 on its bound) may still take the limit
    assert np.mean(logs["converged"][at_end]) >= 0.75
    assert np.median(logs["iterations"][at_end]) <= 10
    assert m["faults"] == {"measurement_noise": list(CAR_NOISE), "input_bias": list(CAR_BIAS),
                           "delay": False, "seed": 0}


def test_the_end_ocp_drops_the_terminal_equality_and_holds_theta_hard():
    """A measurement ahead of p(θ1) (the car cannot drive backwards): with the terminal
    equality the OCP is infeasible; at the end the sample is solved, θ stays at θ1."""
    from drake_mpfc.ocp.sets import TerminalEquality

    ctrl = car_mpfc.controller(car_mpfc.Config())
    assert any(isinstance(s, TerminalEquality) for s in ctrl.ocp.terminal_sets)
    end = ctrl.end_solver.ocp
    assert not any(isinstance(s, TerminalEquality) for s in end.terminal_sets)
    assert not np.asarray(end.soft_state_bounds)[ctrl.nx]  # θ hard
    x = ctrl.problem.path(0.0) + np.array([0.02, -0.01, 0.002])
    z = np.array([2e-12])  # at the end, up to rounding
    assert ctrl.at_end(z)
    d = ctrl.solve(x, z)
    assert d.status.success and not d.status.fallback
    assert np.max(d.x_pred[:, ctrl.nx]) <= 1e-9
    assert d.u[0] == pytest.approx(0.0, abs=1e-6)  # ahead of p(θ1): the car stays
    assert not ctrl.at_end(np.array([-0.01]))
    # the terminal region (5.25) of the robot, an integrator chain: one OCP throughout
    from drake_mpfc.scenarios import robot_mpfc

    robot = robot_mpfc.controller(robot_mpfc.Config())
    assert not robot.end_ocp_differs and robot.end_solver is robot.solver


ROBOT_NOISE, ROBOT_BIAS = (0.002, 0.002, 0.02, 0.02), (20.0, 20.0)


def test_robot_under_noise_and_torque_bias_never_fails_a_solve(documented_metrics):
    """0.002 rad and 0.02 rad/s of noise, 20 N m of torque bias (the car's sizes relative
    to the path and the inputs' working range), from θ = -0.3 on the path at rest: θ
    reaches the end region and stays in its domain, every solve converges (the
    terminal region (5.25) has an interior: it stays in the OCP at the end)."""
    from drake_mpfc.scenarios import robot_mpfc
    from drake_mpfc.thesis.robot import robot_path

    x0 = tuple(np.r_[robot_path()(-0.3), 0.0, 0.0].tolist())
    config = robot_mpfc.Config(x0=x0, theta0=-0.3, measurement_noise=ROBOT_NOISE,
                               input_bias=ROBOT_BIAS, duration=1.2, meshcat=False)
    result = robot_mpfc.run(config, progress=False)
    m, logs = result.metrics, result.logs
    documented_metrics(robot_mpfc, m)
    assert "error" not in m and m["path_end_time"] is not None
    theta = logs["z"][:, 0]
    assert np.all(theta >= -5.3) and np.max(theta) <= 1e-6 * 5.3
    assert m["solver"]["failures"] == 0 and np.all(logs["converged"])
    assert m["final_path_error"] < 5e-3
