"""The README's diagram scripts run as printed and follow their paths."""

import re
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake_mpfc as dm

README = Path(__file__).resolve().parents[1] / "README.md"
LAST_LINE = "Simulator(builder.Build()).AdvanceTo(5.0)"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_diagram_script_and_the_own_plant_excerpt():
    assert len(python_blocks()) == 2


def test_readme_diagram_script_runs_and_follows_the_path():
    code = python_blocks()[0]
    assert code.strip().endswith(LAST_LINE)
    code = code.replace(LAST_LINE, "simulator = Simulator(builder.Build())\n"
                                   "simulator.AdvanceTo(5.0)")
    ns = {}
    exec(compile(code, str(README), "exec"), ns)
    context = ns["simulator"].get_context()
    car, timing, path = ns["car"], ns["timing"], ns["path"]
    x = car.get_state_output_port().Eval(car.GetMyContextFromRoot(context))
    theta = timing.get_z_output_port().Eval(timing.GetMyContextFromRoot(context))[0]
    assert theta > path.domain[0] + 5.0  # moved forward along the path
    assert np.linalg.norm(x - path(min(theta, 0.0))) < 1e-2


def test_readme_own_plant_excerpt_wired_as_the_car_approaches_its_path():
    ns = {}
    exec(compile(python_blocks()[1], str(README), "exec"), ns)
    problem, path = ns["problem"], ns["path"]
    builder = DiagramBuilder()  # the wiring of the first script, the plant in the car's place
    plant = builder.AddSystem(ns["plant"])
    timing = builder.AddSystem(dm.TimingLawSystem(problem.timing, [path.domain[0], 0.0]))
    mpfc = builder.AddSystem(dm.MPFC(problem, period=0.1))
    builder.Connect(plant.get_state_output_port(), mpfc.get_estimated_state_input_port())
    builder.Connect(timing.get_z_output_port(), mpfc.get_path_state_input_port())
    builder.Connect(mpfc.get_control_output_port(), plant.get_control_input_port())
    builder.Connect(mpfc.get_virtual_input_output_port(), timing.get_v_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(3.0)
    context = simulator.get_context()
    x = plant.get_state_output_port().Eval(plant.GetMyContextFromRoot(context))
    theta = timing.get_z_output_port().Eval(timing.GetMyContextFromRoot(context))[0]
    assert theta > path.domain[0] + 2.0  # moved forward along the path
    assert np.linalg.norm(x[:2] - path(theta)) < 1e-2  # 0.8 m at the start
