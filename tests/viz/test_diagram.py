"""Diagram rendering to SVG."""

import shutil

import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Integrator

from drake_mpfc.viz import diagram as diagram_module
from drake_mpfc.viz.diagram import render_diagram


def small_diagram():
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("velocity_source", ConstantVectorSource([1.0]))
    integrator = builder.AddNamedSystem("position_integrator", Integrator(1))
    builder.Connect(source.get_output_port(), integrator.get_input_port())
    diagram = builder.Build()
    diagram.set_name("small_diagram")
    return diagram


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz's dot not installed")
def test_render_diagram_writes_svg_with_system_names(tmp_path):
    path = render_diagram(small_diagram(), tmp_path / "figs" / "diagram.svg")
    assert path.exists()
    text = path.read_text()
    assert "<svg" in text
    assert "velocity_source" in text
    assert "position_integrator" in text


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz's dot not installed")
def test_render_diagram_depth_zero_hides_subsystems(tmp_path):
    text = render_diagram(small_diagram(), tmp_path / "d.svg", max_depth=0).read_text()
    assert "small_diagram" in text
    assert "position_integrator" not in text


def test_render_diagram_says_when_dot_is_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(diagram_module.shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="graphviz"):
        render_diagram(small_diagram(), tmp_path / "d.svg")


def test_render_diagram_refuses_bad_arguments(tmp_path):
    with pytest.raises(TypeError):
        render_diagram("not a diagram", tmp_path / "d.svg")
    with pytest.raises(ValueError, match="max_depth"):
        render_diagram(small_diagram(), tmp_path / "d.svg", max_depth=-1)


@pytest.fixture(scope="module")
def robot_diagram():
    from drake_mpfc.scenarios import robot_mpfc

    return robot_mpfc.build(robot_mpfc.Config(meshcat=False)).diagram


def _port_labels(svg: str) -> set[str]:
    import re

    return set(re.findall(r"<text[^>]*>([^<]+)</text>", svg))


@pytest.mark.skipif(shutil.which("dot") is None, reason="graphviz's dot is not installed")
def test_unconnected_ports_are_hidden_unless_asked_for(robot_diagram, tmp_path):
    """The MultibodyPlant of robot_mpfc has 34 ports, the loop uses 5 of them: hidden by
    default, every connected port (an end of an edge) still labelled."""
    hidden = _port_labels(render_diagram(robot_diagram, tmp_path / "d.svg").read_text())
    shown = _port_labels(render_diagram(robot_diagram, tmp_path / "all.svg",
                                        show_unconnected=True).read_text())
    connected = {"actuation", "state", "geometry_query", "geometry_pose", "estimated_state",
                 "path_state", "control", "virtual_input", "predicted_trajectory", "v", "z"}
    assert connected <= hidden and connected <= shown
    unused = {"applied_spatial_force", "contact_results", "two_link_arm_state",
              "body_poses", "solver_status"}
    assert unused <= shown and not unused & hidden
    assert len(hidden) < len(shown) - 25
    assert any("unconnected ports hidden" in label for label in hidden)
