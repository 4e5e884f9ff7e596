"""Our Clarabel SQP reaches the optimum of an independent CasADi + Ipopt solve of (5.19).

The robot's output-MPFC OCP of Section 5.2.2 at the thesis's initial state, solved by
`SQPSolver` and by the `casadi.Opti` formulation in benchmarks/peers/robot_ipopt.py.
Ipopt starts from our cold start (the rollout of `MPFC._cold_start`), from a neutral
guess (xa0 held, (ũ, 0)) and from our solution: all three must end at our optimum, as
must our SQP from the neutral guess.
All constraints are hard in both; the objectives are the stage costs of the returned
trajectories, which both formulations define identically.
"""

import numpy as np
import pytest

pytest.importorskip("casadi")

from drake_mpfc.ocp.sqp import SQPOptions  # noqa: E402

IPOPT_TOL = 1e-10


@pytest.fixture(scope="module")
def solved(robot_peer):
    peer = robot_peer
    rp = peer.robot_problem()
    ctrl = rp.controller(SQPOptions(max_iterations=200, tolerance=1e-9))
    xa0 = np.r_[rp.x0 + ctrl.branch_offset(rp.x0, rp.z0), rp.z0]
    x_cold, u_cold = ctrl._cold_start(xa0)
    ours = ctrl.solver.solve(xa0, x_cold, u_cold)
    ipopt = peer.RobotIpoptMPFC(rp.region.P_xi, rp.region.c, rp.region.A_z, rp.region.b_z,
                                params=rp.params, tol=IPOPT_TOL)
    starts = {"cold": (x_cold, u_cold), "neutral": (None, None), "ours": (ours.x, ours.u)}
    theirs = {name: ipopt.solve(xa0, x, u) for name, (x, u) in starts.items()}
    print(f"\nours: {ours.status}, {ours.iterations} iterations, J = {ours.objective:.12g}, "
          f"KKT = {ours.kkt_residual:.2e}, {ours.solve_time:.3f} s")
    for name, d in theirs.items():
        print(f"ipopt from {name}: {d['status']}, {d['iterations']} iterations, "
              f"f = {d['objective']:.12g} "
              f"(rel. to ours {(ours.objective - d['objective']) / ours.objective:.1e}), "
              f"max |du| = {np.abs(ours.u - d['u']).max(axis=0)}, {d['solve_time']:.3f} s")
    return dict(ctrl=ctrl, ours=ours, ipopt=ipopt, theirs=theirs, xa0=xa0, rp=rp)


def test_initial_state_is_on_the_paths_branch(solved):
    # docs/thesis_examples.md, erratum ER9 on the initial condition: q2 = 2.43 - 2π.
    np.testing.assert_allclose(solved["xa0"], [-5.86, 2.43 - 2 * np.pi, 0, 0, -5.3, 0],
                               atol=1e-12)


def test_sqp_converges_to_a_kkt_point(solved):
    ours = solved["ours"]
    assert ours.success, ours.status
    assert ours.kkt_residual <= 1e-6
    assert ours.iterations < 200


def test_both_formulations_define_the_same_objective(solved):
    # The peer's own evaluation of our trajectory (its stage cost) equals ours.
    ours = solved["ours"]
    value = solved["ipopt"].evaluate(ours.x, ours.u)["objective"]
    assert value == pytest.approx(ours.objective, rel=1e-12)


@pytest.mark.parametrize("start", ["cold", "neutral", "ours"])
def test_same_optimum_as_ipopt(solved, start):
    ours, theirs = solved["ours"], solved["theirs"][start]
    assert theirs["success"], theirs["status"]
    rel = abs(ours.objective - theirs["objective"]) / abs(theirs["objective"])
    assert rel < 1e-5
    # Ipopt's f is the stage cost of the trajectory it returns.
    assert theirs["objective"] == pytest.approx(
        solved["ipopt"].evaluate(theirs["x"], theirs["u"])["objective"], rel=1e-12)


@pytest.mark.parametrize("who", ["ours", "cold", "neutral"])
def test_constraints_hold(solved, who):
    if who == "ours":
        x, u = solved["ours"].x, solved["ours"].u
    else:
        x, u = solved["theirs"][who]["x"], solved["theirs"][who]["u"]
    ev = solved["ipopt"].evaluate(x, u)
    np.testing.assert_allclose(x[0], solved["xa0"], atol=1e-9)
    assert ev["defect"] <= 1e-8
    assert ev["input"] <= 1e-8
    assert ev["ellipsoid"] <= 1e-8
    assert ev["polytope"] <= 1e-8
    assert ev["speed"] <= 1e-8
    assert ev["path_state"] <= 1e-8


@pytest.mark.parametrize("start", ["cold", "neutral", "ours"])
def test_inputs_and_states_agree(solved, start):
    """Inputs to 1e-5 of their range (0.04 N m, 5e-4 for v), states to 1e-5.

    The cost is flat in u (R = 1e-6 and a torque moves the state by ~h^2/2 B^-1 per
    interval), so u is fixed by the optimum only to about the solvers' tolerances
    scaled by 1e5 or so. It is nearly flat along the path too: our SQP stops where the
    KKT conditions hold to 1e-9 relative, which leaves the nodes a few 1e-6 from
    Ipopt's (one more SQP iteration moves them by 3e-6 and the objective by < 1e-13
    relative). The objective is pinned far tighter (test_same_optimum_as_ipopt).
    """
    ours, theirs = solved["ours"], solved["theirs"][start]
    du = np.abs(ours.u - theirs["u"]).max(axis=0)
    assert np.all(du <= 1e-5 * np.array([8000.0, 8000.0, 100.0]))
    assert np.abs(ours.x - theirs["x"]).max() <= 1e-5


def test_sqp_from_the_neutral_guess_reaches_the_same_optimum(solved):
    ctrl, xa0, ours = solved["ctrl"], solved["xa0"], solved["ours"]
    N = ctrl.ocp.intervals
    neutral = ctrl.solver.solve(xa0, np.tile(xa0, (N + 1, 1)),
                                np.tile(np.r_[solved["rp"].problem.u_offset, 0.0], (N, 1)))
    assert neutral.success, neutral.status
    assert neutral.objective == pytest.approx(solved["theirs"]["neutral"]["objective"],
                                              rel=1e-5)
    assert np.abs(neutral.x - ours.x).max() <= 1e-5  # see test_inputs_and_states_agree
