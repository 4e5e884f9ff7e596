"""Drawing from plain arrays: figures (matplotlib, loaded on first use), MeshCat, diagrams.

Imports nothing else of the package, so any closed loop can use it; the thesis's figures
are in `drake_mpfc.viz.figures`, one module per scenario.
"""

from .diagram import render_diagram
from .meshcat import export_robot_recording, publish_car_run
from .plots import new_figure, save, signal_panels, subplots

__all__ = ["export_robot_recording", "new_figure", "publish_car_run", "render_diagram",
           "save", "signal_panels", "subplots"]
