"""The SQP does not crawl: a step the line search cuts back until it moves nothing ends
the solve as a failed line search does (`drake_mpfc.ocp.sqp.STALLED_MOVE`).

The robot's closed loop of benchmarks/robot_mpfc.py (N = 30, δ = 5 ms, the SQP to
relative stationarity 1e-8) at its path's end: one sample's QP steps were 5e-11 (scaled)
with the stationarity at 1.2e-8 throughout, the line search cut them to lengths ~1e-6,
and the solve took 62 iterations (0.9 s) to end with a failed line search all the same.
"""

import numpy as np

from drake_mpfc.ocp.shooting import rk4
from drake_mpfc.ocp.sqp import SQPOptions, SQPStatus

PERIOD = 0.005


def test_the_robot_sqp_at_a_tight_tolerance_never_crawls(robot_peer):
    rp = robot_peer.robot_problem()
    ctrl = rp.controller(SQPOptions(max_iterations=200, tolerance=1e-8), PERIOD)
    xa, previous, iterations, outcomes = np.r_[rp.x0, rp.z0], None, [], []
    for k in range(700):
        d = ctrl.solve(xa[:4], xa[4:], k * PERIOD, previous)
        assert not d.status.fallback, (k, d.status.message)
        iterations.append(d.status.iterations)
        outcomes.append(d.status.outcome)
        xa = rk4(ctrl.ocp.dynamics, xa, np.r_[d.u, d.v], PERIOD, 5)
        previous = d
    assert xa[4] > -1e-3 and abs(xa[5]) < 1e-2  # the path's end, at rest
    # every sample after the first in at most 12 iterations (the transient's longest is
    # 11); the stalled one is among the few that end with a failed line search
    assert max(iterations[1:]) <= 12, int(np.argmax(iterations[1:])) + 1
    stalled = [k for k, o in enumerate(outcomes) if o is SQPStatus.LINE_SEARCH_FAILED]
    assert 1 <= len(stalled) <= 3 and all(k > 600 for k in stalled), stalled
