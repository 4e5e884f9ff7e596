"""Drawing from plain arrays: figures (matplotlib, loaded on first use), MeshCat, diagrams.

Imports nothing else of the package, so any closed loop can use it: `plot_loop` draws the
standard figures of a loop's logs, `export_robot_recording` plays back any
`MultibodyPlant`'s run in MeshCat, `publish_car_run` the car's. The thesis's figures are
in `drake_mpfc.viz.figures`, one module per scenario.
"""

from .diagram import render_diagram
from .loop_plots import plot_loop
from .meshcat import PathSpace, export_robot_recording, publish_car_run, write_static_html
from .plots import new_figure, save, signal_panels, subplots

__all__ = ["PathSpace", "export_robot_recording", "new_figure", "plot_loop",
           "publish_car_run", "render_diagram", "save", "signal_panels", "subplots",
           "write_static_html"]
