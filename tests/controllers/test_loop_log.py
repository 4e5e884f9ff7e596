"""`LogLoop` finds the loop's signals in the builder, or is told them, and refuses what
cannot be the loop's state or path state."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

import drake_mpfc as dm
from drake_mpfc.plants import Car, CarModel


@pytest.fixture(scope="module")
def problem():
    path = dm.SplinePath([[-4.0, 0.0, 0.0], [-2.0, 0.5, 0.2], [0.0, 0.0, 0.0]])
    return dm.MPFCProblem(plant=CarModel(), path=path, timing=dm.FirstOrderTimingLaw(1e-3),
                          Q=np.diag([1e3, 1e3, 1e3, 1.0]), R=np.diag([1.0, 1.0, 1.0]),
                          horizon=0.5, intervals=5, v_bounds=(0.0, 6.0))


def loop(problem, wire=True):
    builder = DiagramBuilder()
    car = builder.AddSystem(Car(x0=[-4.0, 0.3, 0.0]))
    timing = builder.AddSystem(dm.TimingLawSystem(problem.timing, [problem.path.domain[0]]))
    mpfc = builder.AddSystem(dm.MPFC(problem, period=0.1))
    if wire:
        builder.Connect(car.get_state_output_port(), mpfc.get_estimated_state_input_port())
        builder.Connect(timing.get_z_output_port(), mpfc.get_path_state_input_port())
        builder.Connect(mpfc.get_control_output_port(), car.get_control_input_port())
        builder.Connect(mpfc.get_virtual_input_output_port(), timing.get_v_input_port())
    return builder, car, timing, mpfc


def test_the_defaults_are_what_feeds_the_controller(problem):
    builder, car, timing, mpfc = loop(problem)
    log = dm.LogLoop(builder, mpfc)
    assert log.state_log.get_input_port().size() == 3 and log.decisions is not None
    names = {s.get_name() for s in builder.GetSystems()}
    assert {"state_log", "path_state_log", "control_log", "v_log", "decision_log"} <= names
    sources = {(s.get_system(), s.get_index()) for s in (
        car.get_state_output_port(), timing.get_z_output_port())}
    for sink in (log.state_log, log.path_state_log):
        (system, index), = [src for (dst, _), src in builder.connection_map().items()
                            if dst is sink]
        assert (system, system.get_output_port(index).get_index()) in sources


def test_an_unwired_loop_needs_its_ports(problem):
    builder, car, timing, mpfc = loop(problem, wire=False)
    with pytest.raises(ValueError, match="'estimated_state' is not connected"):
        dm.LogLoop(builder, mpfc)
    log = dm.LogLoop(builder, mpfc, state=car, path_state=timing)  # systems give their ports
    assert log.path_state_log.get_input_port().size() == 1


def test_ports_of_the_wrong_size_or_kind_are_refused(problem):
    builder, car, timing, mpfc = loop(problem, wire=False)
    with pytest.raises(ValueError, match="has 1 entries; the controller measures 3"):
        dm.LogLoop(builder, mpfc, state=timing.get_z_output_port(), path_state=timing)
    with pytest.raises(TypeError, match="get_z_output_port"):
        dm.LogLoop(builder, mpfc, state=car, path_state=car)
    with pytest.raises(TypeError, match="logs an MPFC"):
        dm.LogLoop(builder, car)
