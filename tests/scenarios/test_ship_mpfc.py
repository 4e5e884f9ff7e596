"""Output MPFC of the ship (5.2.3): what Section 5.2.3 and Section 4.3.2 say must hold.

From every initial condition, also from headings with δ(x3, θ) < 0 (4.40) where the
transverse normal form (4.45) is not defined: e -> 0, θ' >= 1.5, |u| <= 0.85, |v| <= 0.2,
no failed solve over about three periods of the path; u, v -> the exact path-following
inputs (4.47) along the loop's own (θ, x3); (θ, x3) -> the forward limit cycle of the zero
dynamics (4.45a), and on the path the loop's (θ, x3) is a solution of (4.45a).
"""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from drake_mpfc.problems import MPFCProblem
from drake_mpfc.scenarios import describe, get_scenario
from drake_mpfc.scenarios import ship_mpfc as ship

U_MAX, V_MAX, THETA_DOT_MIN = 0.85, 0.2, 1.5
AWAY = (0, 2, 4)  # initial conditions heading away from the path's direction, δ < 0
REFINED = dict(intervals=100, substeps=1)  # inputs constant on 5 s instead of 20 s


@pytest.fixture(scope="module")
def thesis_runs():
    """The thesis's settings from every initial condition (≈ 6 s each)."""
    return [ship.run(ship.Config(x0=x0), progress=False) for x0 in ship.INITIAL_CONDITIONS]


@pytest.fixture(scope="module")
def refined_run():
    """Initial condition 5 (δ(0) < 0) with inputs constant on 5 s."""
    config = replace(ship.Config(x0=ship.INITIAL_CONDITIONS[4]), **REFINED)
    return ship.run(config, progress=False)


def test_initial_conditions_include_headings_away_from_the_path(thesis_runs):
    path, spf = ship.path(ship.Config()), ship.analysis(ship.Config())
    for k, (x0, result) in enumerate(zip(ship.INITIAL_CONDITIONS, thesis_runs)):
        theta0 = result.metrics["theta0"]
        # θ(0) from (5.7): a minimiser of ||y(0) - p(θ)||, stationary and inside the domain
        d = path.derivatives(theta0, 2)
        r = np.asarray(x0[:2]) - d[0]
        assert 0 < theta0 < path.domain[1]
        assert abs(r @ d[1]) < 1e-6 * np.linalg.norm(r) * np.linalg.norm(d[1])
        assert d[1] @ d[1] - r @ d[2] > 0
        delta0 = spf.delta(x0[2], theta0)
        assert (delta0 < 0) == (k in AWAY), (k, delta0)


def decisions(result):
    """The predictions of every sample (the ship's log keeps them, 30 samples a run)."""
    log = result.diagram.GetSubsystemByName("decision_log")
    return [SimpleNamespace(t=t, x_pred=x, u_pred=u) for t, x, u in zip(
        log.column("t"), log.column("x_pred"), log.column("u_pred"))]


def test_constraints_and_solver_over_several_periods(thesis_runs):
    for result in thesis_runs:
        logs, m = result.logs, result.metrics
        # |u| <= 0.85, |v| <= 0.2 in every prediction (hard) and in the plant
        for d in decisions(result):
            assert np.all(np.abs(d.u_pred[:, 0]) <= U_MAX + 1e-9)
            assert np.all(np.abs(d.u_pred[:, 1]) <= V_MAX + 1e-9)
            # θ' >= 1.5 is soft (exact penalty): it holds at every node of the prediction
            assert np.min(d.x_pred[:, 5]) >= THETA_DOT_MIN - 1e-6
        assert np.max(np.abs(logs["u"])) <= U_MAX + 1e-9
        assert np.max(np.abs(logs["v"])) <= V_MAX + 1e-9
        # forward motion θ' >= 1.5 always (θ' is linear on each input piece, whose ends
        # are logged)
        assert np.min(logs["z"][:, 1]) >= THETA_DOT_MIN - 1e-6
        # more than two periods of the path, inside the path's domain
        theta = logs["z"][:, 0]
        assert theta[-1] - theta[0] > 2 * ship.PATH_PERIOD
        assert theta[-1] < ship.Config().path_end
        # no failed solve, no fallback
        assert m["solver"]["samples"] == 30
        assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0


def test_prediction_hold_applies_the_open_loop_input_piece_by_piece(thesis_runs):
    """Over [t_k, t_k + δ) the plant gets u*, v* of the OCP on its 20 s pieces (5.19)."""
    result = thesis_runs[0]
    logs, ds = result.logs, decisions(result)
    step = ship.Config().horizon / ship.Config().intervals
    assert step == 20.0
    np.testing.assert_allclose([d.t for d in ds], 60.0 * np.arange(30))
    for d in ds:
        for j in range(3):
            # a log at t shows the input held on (t - 1 s, t]
            inside = (logs["t"] > d.t + j * step) & (logs["t"] <= d.t + (j + 1) * step)
            assert inside.sum() == 20
            np.testing.assert_array_equal(logs["u"][inside, 0], d.u_pred[j, 0])
            np.testing.assert_array_equal(logs["v"][inside, 0], d.u_pred[j, 1])
    # the pieces differ: holding the first one for δ would apply another input
    assert max(np.ptp(d.u_pred[:3, 1]) for d in ds) > 1e-2


def test_path_error_converges(thesis_runs):
    config = ship.Config()
    for k, result in enumerate(thesis_runs):
        m, logs = result.metrics, result.logs
        e = ship.path_error(logs["x"], logs["z"], config)
        assert e[0] > 200.0
        # below 1 m for good before the last 600 s (≈ one period of the path), below
        # 0.1 m at the sampling instants over them
        settled = config.duration - config.window
        assert m["t_below_1m"] is not None and m["t_below_1m"] < settled, k
        assert m["sample_t_below_0.1m"] is not None and m["sample_t_below_0.1m"] <= settled, k
        assert m["max_sample_error_window"] < 0.1, k
        # between samples the 20 s input pieces leave at most ≈ 0.75 m (the tight turns)
        assert m["max_error_window"] < 1.0, k


def test_refined_input_grid_brings_the_error_below_a_centimetre(refined_run, thesis_runs,
                                                               documented_metrics):
    m, coarse = refined_run.metrics, thesis_runs[4].metrics
    documented_metrics(ship, m)
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0
    assert m["delta0"] < 0
    settled = ship.Config().duration - ship.Config().window
    assert m["t_below_1m"] < settled and m["t_below_0.1m"] < settled
    assert m["max_error_window"] < 0.01
    assert m["max_error_window"] < 0.05 * coarse["max_error_window"]


def test_inputs_converge_to_the_exact_path_following_inputs(thesis_runs, refined_run):
    for k, result in enumerate(thesis_runs):
        m = result.metrics
        # over the last 600 s (≈ one period of the path): u, v at the inputs (4.47) along
        # the loop's own (θ, x3), up to what constant 20 s pieces can do
        lo, hi = m["u_P_range"]
        assert lo < -0.7 and hi > 0.7  # u_P itself spans ±0.75 rad there
        assert m["u_deviation_piece_mean_max"] < 0.1, k
        assert m["v_deviation_piece_mean_max"] < 0.02, k
    # the deviation shrinks with the input pieces: 5 s against 20 s, δ(0) < 0
    fine, coarse = refined_run.metrics, thesis_runs[4].metrics
    for key in ("u_deviation_max", "v_deviation_max", "u_deviation_piece_mean_max",
                "v_deviation_piece_mean_max"):
        assert fine[key] < 0.4 * coarse[key], key
    assert fine["u_deviation_piece_mean_max"] < 0.02
    assert fine["v_deviation_piece_mean_max"] < 0.005


def test_internal_dynamics_converge_to_the_forward_limit_cycle(thesis_runs, refined_run):
    spf = ship.analysis(ship.Config())
    for k, result in enumerate(thesis_runs):
        m, logs = result.metrics, result.logs
        delta = spf.delta(logs["x"][:, 2], logs["z"][:, 0])
        # starts with δ < 0 cross δ = 0, where (4.45) is singular, once, to forward motion
        crossings = np.count_nonzero(np.diff(np.sign(delta)))
        assert crossings == (1 if k in AWAY else 0), k
        # over the last 600 s: heading on the forward limit cycle, and (θ, x3) a solution
        # of the zero dynamics (4.45a) from the loop's own (θ, x3) 600 s before the end
        assert m["cycle_heading_deviation_max"] < 0.01, k
        assert m["zero_dynamics_heading_deviation_max"] < 0.01, k
        assert m["zero_dynamics_theta_deviation_max"] < 1.0, k  # of ≈ 4000 m travelled
    assert refined_run.metrics["cycle_heading_deviation_max"] < 1e-3
    assert refined_run.metrics["zero_dynamics_theta_deviation_max"] < 0.05


def test_problem_refuses_a_semidefinite_input_weight_unless_asked():
    config = ship.Config()
    pb = ship.problem(config)
    assert pb.input_weight_semidefinite and np.all(pb.R == 0)
    kwargs = dict(plant=pb.plant, path=pb.path, timing=pb.timing, Q=pb.Q, R=np.zeros((2, 2)),
                  horizon=pb.horizon, error_derivative=True)
    with pytest.raises(ValueError, match="positive definite on the input"):
        MPFCProblem(**kwargs)
    MPFCProblem(**kwargs, input_weight_semidefinite=True)


def test_config_and_run_refuse_bad_settings():
    with pytest.raises(ValueError, match="multiple of the input step"):
        ship.Config(period=50.0)
    with pytest.raises(ValueError, match="x0"):
        ship.Config(x0=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="domain"):
        ship.run(ship.Config(path_end=5000.0), progress=False)


def test_registered_scenario():
    module = get_scenario("ship_mpfc")
    assert module is ship
    summary, section = describe(module)
    assert section == "5.2.3" and "ship" in summary


@pytest.mark.slow
@pytest.mark.parametrize("x0", ship.INITIAL_CONDITIONS[:4])
def test_refined_input_grid_from_the_other_initial_conditions(x0):
    config = replace(ship.Config(x0=x0), duration=900.0, window=400.0, **REFINED)
    m = ship.run(config, progress=False).metrics
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0
    assert m["max_error_window"] < 0.01
    assert m["min_theta_dot"] >= THETA_DOT_MIN - 1e-6
    assert m["cycle_heading_deviation_max"] < 1e-3


@pytest.mark.parametrize("duration", [60.0, 120.0])
def test_short_runs_write_their_figures_and_window_metrics(duration, tmp_path):
    """``--duration`` shorter than the window (600 s) and than one period of the path:
    the three figures and the diagram are written, the window metrics cover the whole
    run and say so (one or two samples of δ = 60 s)."""
    result = ship.run(ship.Config(), out_dir=tmp_path, duration=duration, progress=False)
    m = result.metrics
    assert m["sim_time"] == pytest.approx(duration) and "error" not in m
    assert m["window"] == pytest.approx(duration)
    assert m["solver"]["samples"] == int(duration // 60.0)
    for key in ("max_error_window", "max_sample_error_window", "final_sample_error"):
        assert np.isfinite(m[key]), key
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["diagram.svg", "ship_fig_5_10.png", "ship_fig_5_11.png",
                     "ship_fig_5_9.png"]
    assert all((tmp_path / n).stat().st_size > 1000 for n in names)
