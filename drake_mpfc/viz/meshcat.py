"""MeshCat playback of the robot: the recorded arm, the path in Cartesian space, p(θ).

The `MeshcatVisualizer` records the arm's poses during the simulation; afterwards the
path's image under the forward kinematics (5.21g), the traced tool path and an
animated marker at the current reference p(θ(t)) are added, the recording is
published and `Meshcat.StaticHtml()` is written to OUT/meshcat.html (a file that
plays back in a browser without a server: it starts playing when opened, once, and
stays on the last frame; the Animation controls replay it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform

TOOL_PLANE_Y = 0.09
"""World y of link 2's visuals (models/two_link_arm.urdf): the path is drawn in this
plane, so that under perspective the reference sits on the drawn tool tip."""

REACH = 2.0
"""a1 + a2 [m]: the camera frames the disc the tool can reach around the shoulder."""

_CAMERA_DIRECTION = np.array([0.25, -1.0, 0.2])
"""From the shoulder towards the camera: nearly normal to the arm's x-z plane, a little
from the right and above so the joints' depth shows."""

_FIELD_OF_VIEW = np.radians(75.0)
"""MeshCat's default vertical field of view."""


def _tool_xyz(model, q) -> np.ndarray:
    """3 x K world points of the tool: the arm moves in the world x-z plane."""
    xz = model.tool_position(q)
    return np.vstack([xz[:, 0], np.full(len(xz), TOOL_PLANE_Y), xz[:, 1]])


def _frame_camera(meshcat):
    """Look at the shoulder from where the reach disc (plus a margin) fills the height."""
    distance = 1.1 * REACH / np.tan(_FIELD_OF_VIEW / 2)
    direction = _CAMERA_DIRECTION / np.linalg.norm(_CAMERA_DIRECTION)
    target = np.array([0.0, TOOL_PLANE_Y, 0.0])
    meshcat.SetCameraPose(target + distance * direction, target)


def export_robot_recording(handles, logs, out_dir, fps: float = 50.0) -> Path:
    """Add path, trace and reference to the recording; write OUT/meshcat.html.

    ``fps`` is the rate at which the reference marker is sampled along the run.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    meshcat, vis = handles.meshcat, handles.visualizer
    pb = handles.loop.controller.problem
    model, path = pb.plant, pb.path
    th = np.linspace(*path.domain, 400)
    meshcat.SetLine("/path/desired", _tool_xyz(model, path(th)), 3.0, Rgba(0.1, 0.1, 0.1, 1))
    # Green, not blue: link 2 is blue.
    meshcat.SetLine("/path/traced", _tool_xyz(model, logs["x"][:, :2]), 2.0,
                    Rgba(0.1, 0.6, 0.25, 1))
    # Slightly larger than the tool tip's sphere (r = 0.06) and translucent: on the
    # path the dark tip shows through a red halo, off the path the two separate.
    meshcat.SetObject("/reference", Sphere(0.075), Rgba(0.9, 0.1, 0.1, 0.6))
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    _frame_camera(meshcat)

    vis.StopRecording()
    animation = vis.get_mutable_recording()
    animation.set_autoplay(True)
    # Key the marker on the recording's own frames (the arm's poses are keyed there
    # too), through the last one, so the two stay in step and end together.
    t = logs["t"]
    rate = animation.frames_per_second()
    last = animation.frame(t[-1])
    frames = np.unique(np.round(np.arange(0.0, t[-1], 1.0 / fps) * rate).astype(int))
    frames = np.append(frames[frames < last], last)
    theta = np.interp(animation.start_time() + frames / rate, t, logs["z"][:, 0])
    ref = _tool_xyz(model, path(np.clip(theta, *path.domain)))
    for k, frame in enumerate(frames):
        animation.SetTransform(int(frame), "/reference", RigidTransform(ref[:, k]))
    vis.PublishRecording()
    out = Path(out_dir) / "meshcat.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(meshcat.StaticHtml())
    return out
