"""The ship's MPFC with the QP levers of `SQPOptions` (benchmarks/ship_mpfc.py)."""

from dataclasses import replace

import numpy as np
import pytest

from drake_mpfc.ocp.sqp import SQPOptions, SQPStatus
from drake_mpfc.scenarios import ship_mpfc as ship


def test_controller_takes_the_options_given():
    config = ship.Config()
    default = ship.controller(config).solver.options
    assert default.max_iterations == config.max_iterations and default.condensing == 1
    rti = ship.controller(config, SQPOptions(max_iterations=1, condensing=3)).solver.options
    assert (rti.max_iterations, rti.condensing, rti.bound_screening) == (1, 3, 3.0)


@pytest.mark.xfail(strict=True, reason="condensing 3 on N = 100 (a last block of one "
                   "interval): the SQP's step in the last input, which only x_N sees, "
                   "stays O(1) at a stationary point; 200 iterations, no convergence "
                   "(benchmarks/repro/ship_condensing_convergence.py)")
def test_condensed_full_sqp_converges_on_the_refined_grid():
    config = replace(ship.Config(x0=ship.INITIAL_CONDITIONS[1]), intervals=100, substeps=1)
    ctrl = ship.controller(config, SQPOptions(max_iterations=config.max_iterations,
                                              condensing=3))
    z0 = ship.initial_path_state(config, ctrl.problem)
    sol = ctrl.solve(np.array(config.x0), z0, 0.0).solution
    assert sol.status is SQPStatus.CONVERGED
