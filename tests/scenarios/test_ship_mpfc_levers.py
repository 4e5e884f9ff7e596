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


def test_condensed_full_sqp_converges_on_the_refined_grid():
    """N = 100 in blocks of 3 leaves a last block of one interval whose input only x_N
    sees (no cost on it): a valley the QP barely curves (its regularisation only), along
    which the condensed QP's step stayed O(1) at a stationary point and the SQP ran to
    its limit. The KKT check at the new point after a step with a stationary QP
    certifies the point: the sparse QP's optimum."""
    config = replace(ship.Config(x0=ship.INITIAL_CONDITIONS[1]), intervals=100, substeps=1)
    sols = []
    for block in (1, 3):
        ctrl = ship.controller(config, SQPOptions(max_iterations=config.max_iterations,
                                                  condensing=block))
        z0 = ship.initial_path_state(config, ctrl.problem)
        sol = ctrl.solve(np.array(config.x0), z0, 0.0).solution
        assert sol.status is SQPStatus.CONVERGED, block
        assert sol.kkt_residual <= ctrl.solver.options.tolerance
        sols.append(sol)
    sparse, condensed = sols
    assert condensed.iterations <= sparse.iterations + 2
    assert condensed.objective == pytest.approx(sparse.objective, rel=1e-9)
