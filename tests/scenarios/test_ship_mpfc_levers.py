"""The ship's MPFC with the QP levers of `SQPOptions` (benchmarks/ship_mpfc.py)."""

from drake_mpfc.ocp.sqp import SQPOptions
from drake_mpfc.scenarios import ship_mpfc as ship


def test_controller_takes_the_options_given():
    config = ship.Config()
    default = ship.controller(config).solver.options
    assert default.max_iterations == config.max_iterations and default.condensing == 1
    rti = ship.controller(config, SQPOptions(max_iterations=1, condensing=3)).solver.options
    assert (rti.max_iterations, rti.condensing, rti.bound_screening) == (1, 3, 3.0)
