"""The README's diagram scripts run as printed and follow their paths."""

import os
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake_mpfc as dm

README = Path(__file__).resolve().parents[1] / "README.md"
LAST_LINE = "Simulator(builder.Build()).AdvanceTo(5.0)"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_the_diagram_script_the_own_plant_excerpt_and_the_own_loop():
    assert len(python_blocks()) == 3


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


OWN_LOOP_END = "simulator.AdvanceTo(2.0)"


@pytest.fixture(scope="module")
def own_loop(tmp_path_factory):
    """The README's own loop (the arm on a path of its own), 0.6 s of it, run in a
    folder of its own (it writes out/my_arm)."""
    code = python_blocks()[2]
    assert OWN_LOOP_END in code
    folder = tmp_path_factory.mktemp("own_loop")
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        ns = {}
        exec(compile(code.replace(OWN_LOOP_END, "simulator.AdvanceTo(0.6)"), str(README),
                     "exec"), ns)
    finally:
        os.chdir(cwd)
    return ns, folder / "out" / "my_arm"


def test_readme_own_loop_follows_its_path_and_writes_figures_and_page(own_loop):
    ns, out = own_loop
    logs, path = ns["logs"], ns["path"]
    assert logs["t"][-1] == pytest.approx(0.6)
    assert logs["path_error"][0] == pytest.approx(0.39, abs=0.01)  # as the comment says
    assert logs["path_error"][-1] < 1e-3  # on the path after 0.6 s
    assert np.all(logs["z"][:, 1] >= -1e-9) and logs["z"][-1, 0] > path.domain[0]
    names = {p.name for p in out.iterdir()}
    assert names == {"meshcat.html"} | {f"loop_{k}.png" for k in ns["figures"]}
    assert ns["page"] == Path("out/my_arm/meshcat.html")  # relative, as given


@pytest.mark.browser
def test_readme_own_loop_page_shows_the_arm_its_path_and_the_trace(own_loop, screenshot,
                                                                    colour_pixels):
    from drake_mpfc.viz.meshcat import DESIRED, TRACED

    _, out = own_loop
    colours = {"link1": (0.95, 0.5, 0.1), "link2": (0.15, 0.4, 0.85),  # the URDF's
               "path": (DESIRED.r(), DESIRED.g(), DESIRED.b()),
               "trace": (TRACED.r(), TRACED.g(), TRACED.b())}
    png = screenshot(out / "meshcat.html")
    scene = colour_pixels(png, colours, (slice(140, None), slice(None)))  # below the legend
    legend = colour_pixels(png, colours, (slice(0, 140), slice(0, 260)))
    assert min(scene["link1"], scene["link2"]) > 300, scene
    assert scene["path"] > 100 and scene["trace"] > 50, scene
    assert legend["path"] > 30 and legend["trace"] > 30, legend  # the legend's swatches
