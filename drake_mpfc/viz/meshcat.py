"""MeshCat playback of the path-following runs: the robot's recording, the car's run.

Robot (`export_robot_recording`): the `MeshcatVisualizer` records the arm's poses
during the simulation; afterwards the path's image under the forward kinematics
(5.21g), the traced tool path and an animated marker at the current reference
p(θ(t)) are added, the recording is published and `Meshcat.StaticHtml()` is written
to OUT/meshcat.html (a file that plays back in a browser without a server: it starts
playing when opened, once, and stays on the last frame; the Animation controls
replay it).

Car (`publish_car_run`): the car (5.13) has no geometry of its own; its logged run is
drawn as a box moving along the trace in the x1-x2 plane, with the path (5.14) and
the marker at p(θ(t)), as a MeshCat animation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Box, MeshcatAnimation, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

TOOL_PLANE_Y = 0.09
"""World y of link 2's visuals (models/two_link_arm.urdf): the path is drawn in this
plane, so that under perspective the reference sits on the drawn tool tip."""

_CAMERA_DIRECTION = np.array([0.25, -1.0, 0.2])
"""From the shoulder towards the camera: nearly normal to the arm's x-z plane, a little
from the right and above so the joints' depth shows."""

_FIELD_OF_VIEW = np.radians(75.0)
"""MeshCat's default vertical field of view."""

_DESIRED = Rgba(0.1, 0.1, 0.1, 1)
_TRACED = Rgba(0.1, 0.6, 0.25, 1)
_REFERENCE = Rgba(0.9, 0.1, 0.1, 0.6)


def _in_tool_plane(xz) -> np.ndarray:
    """3 x K world points of tool positions: (K, 3) as they are, (K, 2) in the arm's
    plane (the planar arm moves in the world x-z plane)."""
    xz = np.asarray(xz, dtype=float)
    if xz.shape[1] == 3:
        return xz.T.copy()
    return np.vstack([xz[:, 0], np.full(len(xz), TOOL_PLANE_Y), xz[:, 1]])


def _frame_camera(meshcat, reach: float, target=None, direction=None):
    """Look at ``target`` (default the planar arm's shoulder) from ``direction`` (default
    nearly normal to its plane) where a sphere of radius ``reach`` (plus a margin) fills
    the view's height."""
    distance = 1.1 * reach / np.tan(_FIELD_OF_VIEW / 2)
    direction = np.asarray(_CAMERA_DIRECTION if direction is None else direction, float)
    direction = direction / np.linalg.norm(direction)
    target = (np.array([0.0, TOOL_PLANE_Y, 0.0]) if target is None
              else np.asarray(target, dtype=float))
    meshcat.SetCameraPose(target + distance * direction, target)


def export_robot_recording(handles, logs, out_dir, fps: float = 50.0, *, tool=None,
                           reference=None, reach=None, marker_radius: float = 0.075,
                           camera_target=None, camera_direction=None) -> Path:
    """Add path, trace and reference to the recording; write OUT/meshcat.html.

    ``fps`` is the rate at which the reference marker is sampled along the run. The
    tool's positions (K, 2) in the arm's plane: ``tool(x)`` of the logged states and
    ``reference(θ)`` of the path; by default the joint-space path's image under the
    forward kinematics (5.21g) of the problem's plant (``tool_position``). ``reach``:
    a1 + a2 by default, the radius the camera frames. A robot whose tool moves in space
    returns (K, 3) world points from ``tool`` and ``reference``; ``camera_target`` and
    ``camera_direction`` then place the camera (default: the planar arm's shoulder,
    looking nearly normal to its plane), ``marker_radius`` sizes the reference marker.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    meshcat, vis = handles.meshcat, handles.visualizer
    pb = handles.loop.controller.problem
    model, path = pb.plant, pb.path
    if tool is None:
        def tool(x):
            return model.tool_position(x[:, :2])
    if reference is None:
        def reference(theta):
            return model.tool_position(path(theta))
    if reach is None:
        reach = model.params.a1 + model.params.a2
    th = np.linspace(*path.domain, 400)
    meshcat.SetLine("/path/desired", _in_tool_plane(reference(th)), 3.0, _DESIRED)
    # Green, not blue: link 2 is blue.
    meshcat.SetLine("/path/traced", _in_tool_plane(tool(logs["x"])), 2.0, _TRACED)
    # Slightly larger than the tool tip's sphere (r = 0.06) and translucent: on the
    # path the dark tip shows through a red halo, off the path the two separate.
    meshcat.SetObject("/reference", Sphere(marker_radius), _REFERENCE)
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    _frame_camera(meshcat, reach, camera_target, camera_direction)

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
    ref = _in_tool_plane(reference(np.clip(theta, *path.domain)))
    for k, frame in enumerate(frames):
        animation.SetTransform(int(frame), "/reference", RigidTransform(ref[:, k]))
    vis.PublishRecording()
    out = Path(out_dir) / "meshcat.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(meshcat.StaticHtml())
    return out


def publish_car_run(meshcat, path, logs, fps: float = 30.0) -> MeshcatAnimation:
    """Draw a car run (logs of `collect_logs`) in ``meshcat`` and play it as an animation.

    The path's and the car's (x1, x2) lie in the world x-y plane; the car is a box
    turned by its heading x3. Returns the animation (already set in ``meshcat``).
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    t, x = logs["t"], logs["x"]
    th = np.linspace(*path.domain, 600)
    p = path(th)

    def ground(xy, height=0.0):
        return np.vstack([xy[:, 0], xy[:, 1], np.full(len(xy), height)])

    meshcat.Delete("/car_run")
    meshcat.SetLine("/car_run/path/desired", ground(p), 3.0, _DESIRED)
    meshcat.SetLine("/car_run/path/traced", ground(x), 2.0, _TRACED)
    meshcat.SetObject("/car_run/car", Box(1.6, 0.8, 0.5), Rgba(0.15, 0.4, 0.85, 1))
    meshcat.SetObject("/car_run/reference", Sphere(0.4), _REFERENCE)
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)

    # Look down on the box around path and trace, tilted towards +x2.
    points = np.vstack([p[:, :2], x[:, :2]])
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = np.r_[(lo + hi) / 2, 0.0]
    half = max((hi[1] - lo[1]) / 2, (hi[0] - lo[0]) / 2 / 1.3)  # for windows wider than 1.3
    distance = 1.15 * half / np.tan(_FIELD_OF_VIEW / 2)
    direction = np.array([0.0, -0.5, 1.0]) / np.linalg.norm([0.0, -0.5, 1.0])
    meshcat.SetCameraPose(centre + distance * direction, centre)

    animation = MeshcatAnimation(fps)
    # Frame k shows time k / fps (the last frame the end of the run: np.interp holds it).
    times = np.arange(int(np.ceil(t[-1] * fps - 1e-9)) + 1) / fps
    states = np.column_stack([np.interp(times, t, x[:, i]) for i in range(x.shape[1])])
    refs = path(np.clip(np.interp(times, t, logs["z"][:, 0]), *path.domain))
    for k, (xk, rk) in enumerate(zip(states, refs)):
        pose = RigidTransform(RotationMatrix.MakeZRotation(xk[2]), [xk[0], xk[1], 0.25])
        animation.SetTransform(k, "/car_run/car", pose)
        animation.SetTransform(k, "/car_run/reference", RigidTransform([rk[0], rk[1], 0.25]))
    meshcat.SetAnimation(animation)
    return animation
