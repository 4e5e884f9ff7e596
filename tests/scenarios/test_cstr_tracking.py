"""The CSTR of Section 3.5.5: tracking NMPC (3.15) against the 2-DoF controller.

What must hold (the thesis's claims): from every initial state of the spread the NMPC
keeps the input and state constraints at every sample, ends every accepted prediction in
L~_{t_k+T_p}, solves every OCP (recursive feasibility), and its tracking error vanishes
(below 1e-4 once the reference has ended); it tracks at a lower integrated cost and enters
the 1% band sooner than the 2-DoF controller, which violates the state constraints from
the designated initial state; the time-varying terminal region is larger than the largest
constant-level one.

The default run covers the whole spread over the first 3 min (where the transients are)
and the designated initial state past the reference's end (20 min); the full spread over
25 min is marked slow.
"""

import numpy as np
import pytest

from drake_mpfc.scenarios import cstr_tracking as ct
from drake_mpfc.scenarios import describe, get_scenario

DESIGNATED = (0.5, 360.0)
"""The initial state from which the clipped 2-DoF loop runs away above T = 400 K."""


@pytest.fixture(scope="module")
def config():
    return ct.Config()


@pytest.fixture(scope="module")
def design(config):
    return ct.design(config)


@pytest.fixture(scope="module")
def spread(config, tmp_path_factory):
    """The whole spread, both controllers, over the first 3 min, figures written."""
    return ct.run(config, out_dir=tmp_path_factory.mktemp("cstr"), duration=3.0,
                  progress=False)


def check_nmpc(result, design, horizon=1.0):
    """Constraints, terminal region and feasibility of every NMPC sample of a run."""
    logs, m = result.logs, result.metrics
    model, ls, riccati = design.model, design.level_sets, design.riccati
    u = logs["nmpc_sample_u"]
    assert np.all(u >= model.input_bounds.lower - 1e-9)
    assert np.all(u <= model.input_bounds.upper + 1e-9)
    assert np.max(model.state_bounds.violation(logs["nmpc_x"])) == 0.0
    # recursive feasibility: every OCP solved, none relaxed, the first one included
    assert np.all(logs["nmpc_success"]) and not np.any(logs["nmpc_fallback"])
    assert m["solver"]["failures"] == 0 and m["solver"]["fallbacks"] == 0
    # (3.15e) at the end of every accepted prediction, from the design's own data
    t_end = logs["nmpc_sample_t"] + horizon
    e_end = logs["nmpc_x_end"] - design.reference.state(t_end)
    V = riccati.V(t_end, e_end)
    assert np.all(V <= ls.pi_tilde_at(t_end) ** 2 * (1 + 1e-6))
    assert m["max_terminal_violation"] <= 1e-6


def test_spread_nmpc_constraints_terminal_region_feasibility(spread, design):
    check_nmpc(spread, design)
    assert spread.logs["nmpc_x"].shape[1] == len(ct.INITIAL_STATES)
    for entry in spread.metrics["comparison"]:
        assert entry["nmpc"]["first_sample_feasible"]
        assert entry["nmpc"]["infeasible_samples_after_first"] == 0
        assert entry["nmpc"]["state_violation_count"] == 0


def test_spread_comparison_nmpc_against_two_dof(spread, documented_metrics):
    """Fig. 3.6: the NMPC converges fast from all initial states, the 2-DoF loop is slow
    for some and violates the state constraints from one."""
    documented_metrics(ct, spread.metrics)
    for entry in spread.metrics["comparison"]:
        nmpc, two_dof = entry["nmpc"], entry["two_dof"]
        assert nmpc["tracking_cost"] < two_dof["tracking_cost"]
        assert nmpc["band_time"] is not None and nmpc["band_time"] < 3.0
        assert two_dof["band_time"] is None or nmpc["band_time"] < two_dof["band_time"]
        assert two_dof["max_input_violation"] == 0.0  # clipped
        violates = two_dof["state_violation_count"] > 0
        assert violates == (tuple(entry["x0"]) == DESIGNATED)
    bad = next(e for e in spread.metrics["comparison"] if tuple(e["x0"]) == DESIGNATED)
    assert bad["two_dof"]["max_temperature"] > 400.0
    assert bad["nmpc"]["max_temperature"] < 400.0
    # the thesis's "slow for some": a 2-DoF loop still outside the band at 3 min
    assert any(e["two_dof"]["band_time"] is None for e in spread.metrics["comparison"])


def test_figures_written(spread):
    names = sorted(p.name for p in spread.figures)
    assert names == ["cstr_fig_3_4_reference.png", "cstr_fig_3_5_level_sets.png",
                     "cstr_fig_3_6_closed_loops.png"]
    assert all(p.stat().st_size > 10_000 for p in spread.figures)


def test_designated_state_converges_after_the_reference_ends(config, design):
    """From the initial state that makes the 2-DoF loop run away, the NMPC error is below
    1e-4 everywhere after T = 18 min; both loops, past the reference's end."""
    result = ct.run(ct.Config(initial_states=(DESIGNATED,)), duration=20.0, progress=False)
    check_nmpc(result, design)
    nmpc = result.metrics["comparison"][0]["nmpc"]
    assert nmpc["max_error_after_reference_end"] < 1e-4
    assert result.metrics["final_tracking_error"] < 1e-4
    logs = result.logs
    after = logs["t"] >= design.reference.T
    err = np.linalg.norm(logs["nmpc_x"][after, 0] - logs["x_r"][after], axis=1)
    assert np.max(err) < 1e-4


def test_time_varying_terminal_region_is_larger(design):
    """Section 3.5.5: a constant level c <= min π~ is much smaller than π~(t)."""
    m = ct.design_metrics(design)
    ls = design.level_sets
    assert m["pi_tilde_le_pi"]
    assert m["constant_level"] <= ls.pi_tilde.min() + 1e-12
    assert m["volume_ratio_min"] >= 1.0 - 1e-9
    assert m["volume_ratio_mean"] > 2.0
    assert m["grid_points"] == 18001  # the thesis's δt = 1e-3 min on [0, 18]
    # the tube of Fig. 3.6 is the projection of L~_t onto the axes: attained on the boundary
    t = np.linspace(0.0, 18.0, 19)
    half = ct.terminal_tube(design, t)
    M, r = ls.terminal_region(t)
    for i in range(2):
        direction = np.linalg.solve(M, np.eye(2)[i])  # maximiser of e_i over {eᵀMe <= r²}
        e = r[:, None] * direction / np.sqrt(direction[:, i])[:, None]
        np.testing.assert_allclose(np.einsum("ki,kij,kj->k", e, M, e), r**2, rtol=1e-9)
        np.testing.assert_allclose(e[:, i], half[:, i], rtol=1e-9)
    # "only small temperature and larger concentration deviations", relative to x_r
    x_r = design.reference.state(t)
    assert np.all(half[:, 0] / x_r[:, 0] > 10 * half[:, 1] / x_r[:, 1])


def test_design_is_computed_once(config):
    first = ct.design(config)
    assert ct.design(ct.Config(duration=3.0)) is first  # not a design parameter


def test_registered():
    module = get_scenario("cstr_tracking")
    assert module is ct
    summary, section = describe(module)
    assert section == "3.5.5" and "CSTR" in summary


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="initial_states"):
        ct.Config(initial_states=((0.5,),))
    with pytest.raises(ValueError, match="inverted"):
        ct.Config(state_lower=(0.9, 300.0), state_upper=(0.1, 400.0))
    with pytest.raises(ValueError, match="exceeds the horizon"):
        ct.Config(period=2.0)
    with pytest.raises(ValueError, match="band"):
        ct.Config(band=1.5)
    with pytest.raises(ValueError, match="duration"):
        ct.Config(duration=0.0)


@pytest.mark.slow
def test_full_spread_over_25_minutes(config, design):
    result = ct.run(config, progress=False)
    check_nmpc(result, design)
    for entry in result.metrics["comparison"]:
        nmpc, two_dof = entry["nmpc"], entry["two_dof"]
        assert nmpc["max_error_after_reference_end"] < 1e-4
        assert nmpc["final_tracking_error"] < 1e-4
        assert nmpc["tracking_cost"] < two_dof["tracking_cost"]
        assert two_dof["band_time"] is None or nmpc["band_time"] < two_dof["band_time"]
        assert (two_dof["state_violation_count"] > 0) == (tuple(entry["x0"]) == DESIGNATED)
