"""MeshCat playback of the robot: the recorded arm, the path in Cartesian space, p(θ).

The `MeshcatVisualizer` records the arm's poses during the simulation; afterwards the
path's image under the forward kinematics (5.21g), the traced tool path and an
animated marker at the current reference p(θ(t)) are added, the recording is
published and `Meshcat.StaticHtml()` is written to OUT/meshcat.html (a file that
plays back in a browser without a server).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform


def _tool_xyz(model, q) -> np.ndarray:
    """3 x K world points of the tool: the arm moves in the world x-z plane."""
    xz = model.tool_position(q)
    return np.vstack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]])


def export_robot_recording(handles, logs, out_dir, fps: float = 50.0) -> Path:
    """Add path, trace and reference to the recording; write OUT/meshcat.html."""
    meshcat, vis = handles.meshcat, handles.visualizer
    pb = handles.loop.controller.problem
    model, path = pb.plant, pb.path
    th = np.linspace(*path.domain, 400)
    meshcat.SetLine("/path/desired", _tool_xyz(model, path(th)), 3.0, Rgba(0.1, 0.1, 0.1, 1))
    q = logs["x"][:, :2]
    meshcat.SetLine("/path/traced", _tool_xyz(model, q), 2.0, Rgba(0.0, 0.45, 0.9, 1))
    meshcat.SetObject("/reference", Sphere(0.06), Rgba(0.9, 0.1, 0.1, 1))
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetCameraPose(np.array([0.0, -6.0, 0.5]), np.array([0.0, 0.0, 0.0]))
    vis.StopRecording()
    animation = vis.get_mutable_recording()
    ref = _tool_xyz(model, path(np.clip(logs["z"][:, 0], *path.domain)))
    t = logs["t"]
    for k in np.unique(np.searchsorted(t, np.arange(0.0, t[-1], 1.0 / fps))):
        animation.SetTransform(animation.frame(t[k]), "/reference",
                               RigidTransform(ref[:, min(k, ref.shape[1] - 1)]))
    vis.PublishRecording()
    out = Path(out_dir) / "meshcat.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(meshcat.StaticHtml())
    return out
