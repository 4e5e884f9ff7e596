"""MeshCat playback of path-following runs, from plain arrays: any robot, the car.

Every playback shows the desired path, the trace of the tool (or the car) growing with
time, a marker at the reference p(θ(t)) and, in the static page
(`write_static_html`), a legend and the current t and θ on screen.

Robot (`export_robot_recording`): any `MultibodyPlant` drawn by a `MeshcatVisualizer`
in a Diagram. Its logged configurations q(t) are replayed into a MeshCat recording at
``fps``; the tool is a point of a frame of the plant, placed by forward kinematics; the
path is given in joint space (p(θ) is a configuration: the tool's image of it is drawn)
or in task space (p(θ) is the tool's position). Bodies welded to the world (a pedestal,
a base) are drawn translucent, so they do not hide the path.

Car (`publish_car_run`): the car (5.13) has no geometry of its own; its run is drawn
as a box moving along the trace in the x1-x2 plane.

A static page plays back in a browser without a server: it starts playing when opened,
once, and stays on the last frame; the Animation controls replay it.
"""

from __future__ import annotations

import enum
import json
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, MeshcatAnimation, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

_CAMERA_DIRECTION = np.array([0.25, -1.0, 0.2])
"""From the target towards the camera: nearly normal to the world x-z plane, a little
from the right and above so the depth shows."""

_FIELD_OF_VIEW = np.radians(75.0)
"""MeshCat's default vertical field of view."""

DESIRED = Rgba(0.7, 0.1, 0.65, 1)
"""The path: magenta, apart from the arm's orange and blue links, the trace and marker."""
TRACED = Rgba(0.1, 0.6, 0.25, 1)
REFERENCE = Rgba(0.9, 0.1, 0.1, 0.6)
FIXED_OPACITY = 0.3
"""Opacity of the bodies welded to the world in a robot's playback."""

TRACE_SEGMENTS = 100
"""The trace is shown in at most this many pieces, each made visible at its time."""


class PathSpace(enum.Enum):
    """Where a robot's path lies."""

    JOINT = "joint"
    """p(θ) is a configuration q; the tool's position is its forward kinematics."""
    TASK = "task"
    """p(θ) is the tool's position (``output_axes`` say which world axes)."""


def _path_function(path, domain=None):
    """(p: θ -> (K, d), (θ0, θ1)) of a callable path (with ``domain`` or an argument
    ``domain``) or of samples (theta (M,), points (M, d)), interpolated linearly."""
    if callable(path):
        domain = getattr(path, "domain", None) if domain is None else domain
        if domain is None:
            raise ValueError("a path given as a function needs its domain (θ0, θ1)")
        return (lambda th: np.asarray(path(th), dtype=float).reshape(len(th), -1)), \
            tuple(map(float, domain))
    theta, points = (np.asarray(a, dtype=float) for a in path)
    points = points.reshape(len(theta), -1)
    if theta.ndim != 1 or len(theta) < 2 or np.any(np.diff(theta) <= 0):
        raise ValueError("path samples need increasing θ (M >= 2) and points (M, d)")

    def p(th):
        return np.column_stack([np.interp(th, theta, c) for c in points.T])

    return p, (float(theta[0]), float(theta[-1]))


def frame_times(t_end: float, fps: float) -> np.ndarray:
    """Frame k shows time k / fps; the last frame the end of the run."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return np.arange(int(np.ceil(t_end * fps - 1e-9)) + 1) / fps


def _interp(times, t, values) -> np.ndarray:
    values = np.asarray(values, dtype=float).reshape(len(t), -1)
    return np.column_stack([np.interp(times, t, c) for c in values.T])


def draw_playback(meshcat, animation, prefix: str, path_points, trace_t, trace_points,
                  reference_points, marker_radius: float) -> None:
    """The path (3, M), the trace (3, K) at times ``trace_t`` growing frame by frame, and
    the marker at ``reference_points`` (3, F), one per frame of ``animation``."""
    fps = animation.frames_per_second()
    meshcat.SetLine(f"{prefix}/path", np.asarray(path_points, dtype=float), 3.0, DESIRED)
    frames = reference_points.shape[1]
    ends = np.unique(np.linspace(0, frames - 1, min(frames, TRACE_SEGMENTS + 1)).astype(int))
    k_trace = np.floor(np.asarray(trace_t) * fps + 1e-6).astype(int)
    for j, (a, b) in enumerate(zip(ends[:-1], ends[1:])):
        inside = np.flatnonzero((k_trace >= a) & (k_trace <= b))
        if inside.size == 0:
            continue
        first = max(inside[0] - 1, 0)  # joined to the previous piece
        piece = f"{prefix}/trace/{j}"
        meshcat.SetLine(piece, trace_points[:, first:inside[-1] + 1], 2.0, TRACED)
        if a > 0:  # hidden until its first frame
            animation.SetProperty(0, piece, "visible", False)
            animation.SetProperty(int(a), piece, "visible", True)
    meshcat.SetObject(f"{prefix}/reference", Sphere(marker_radius), REFERENCE)
    for k in range(frames):
        animation.SetTransform(k, f"{prefix}/reference", RigidTransform(reference_points[:, k]))
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)


def frame_camera(meshcat, points, direction=None, target=None, reach=None) -> None:
    """Look at ``target`` (default the centre of ``points`` (3, K)) from ``direction`` where
    a sphere of radius ``reach`` (default: holding the points) fills the view's height."""
    points = np.asarray(points, dtype=float)
    lo, hi = points.min(axis=1), points.max(axis=1)
    target = (lo + hi) / 2 if target is None else np.asarray(target, dtype=float)
    if reach is None:
        reach = max(float(np.max(np.linalg.norm(points - target[:, None], axis=0))), 1e-3)
    direction = np.asarray(_CAMERA_DIRECTION if direction is None else direction, float)
    distance = 1.2 * reach / np.tan(_FIELD_OF_VIEW / 2)
    meshcat.SetCameraPose(target + distance * direction / np.linalg.norm(direction), target)


def _css(c: Rgba) -> str:
    return f"rgb({round(255 * c.r())}, {round(255 * c.g())}, {round(255 * c.b())})"


def write_static_html(meshcat, out, legend, times, theta, fps: float, title: str = "") -> Path:
    """Write ``meshcat.StaticHtml()`` to the file ``out`` with an overlay: a legend
    ([(label, Rgba)]) and t and θ of the frame shown (``times``, ``theta`` per frame)."""
    rows = "".join(f'<div><span style="display:inline-block;width:1.6em;height:0.35em;'
                   f'vertical-align:middle;margin-right:0.5em;background:{_css(c)}"></span>'
                   f"{label}</div>" for label, c in legend)
    head = f"<div style='font-weight:bold'>{title}</div>" if title else ""
    overlay = f"""
<div id="mpfc-overlay" style="position:fixed;left:12px;top:12px;z-index:10;padding:8px 12px;
 background:rgba(255,255,255,0.85);font:14px sans-serif;color:#222;border-radius:4px">
 {head}{rows}<div id="mpfc-clock" style="margin-top:6px;font-family:monospace"></div></div>
<script>
(function() {{
  const T = {json.dumps(np.round(times, 4).tolist())};
  const TH = {json.dumps(np.round(theta, 5).tolist())};
  const clock = document.getElementById("mpfc-clock");
  function show() {{
    const a = (typeof viewer !== "undefined") ? viewer.animator : null;
    const k = Math.min(T.length - 1, Math.max(0, Math.round((a ? a.time : 0) * {fps})));
    clock.textContent = "t = " + T[k].toFixed(2) + " s   θ = " + TH[k].toFixed(3);
    requestAnimationFrame(show);
  }}
  show();
}})();
</script>
"""
    html = meshcat.StaticHtml()
    at = html.rfind("</body>")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html[:at] + overlay + html[at:] if at >= 0 else html + overlay)
    return out


# --------------------------------------------------------------------------- robots

def _only(diagram, kind, what: str):
    found = [s for s in diagram.GetSystems() if isinstance(s, kind)]
    if len(found) != 1:
        raise ValueError(f"the diagram must hold one {what}, it holds {len(found)}")
    return found[0]


def _tool_positions(plant, context, frame, point, q) -> np.ndarray:
    """3 x K world positions of ``point`` of ``frame`` at the configurations q (K, nq)."""
    out = np.empty((3, len(q)))
    for k, qk in enumerate(q):
        plant.SetPositions(context, qk)
        out[:, k] = plant.CalcPointsPositions(context, frame, point, plant.world_frame())[:, 0]
    return out


def _translucent_fixed_bodies(meshcat, plant, scene_graph, prefix: str = "visualizer"):
    """Draw the visuals of the bodies welded to the world at `FIXED_OPACITY`."""
    inspector = scene_graph.model_inspector()
    for body in plant.GetBodiesWeldedTo(plant.world_body()):
        if body.index() == plant.world_body().index():
            continue
        scope = plant.GetModelInstanceName(body.model_instance())
        for gid in plant.GetVisualGeometriesForBody(body):
            name = inspector.GetName(gid).replace("::", "/")
            path = f"/drake/{prefix}/{scope}/{body.name()}/{name}"
            if meshcat.HasPath(path):
                meshcat.SetProperty(path, "modulated_opacity", FIXED_OPACITY)


def export_robot_recording(meshcat, diagram, t, q, theta, path, out=None, *,
                           space: PathSpace | str = PathSpace.JOINT, tool_frame="tool",
                           tool_offset=(0.0, 0.0, 0.0), output_axes=None, domain=None,
                           fps: float = 50.0, marker_radius=None, camera_target=None,
                           camera_direction=None, reach=None, title: str = ""):
    """Replay a robot's run in ``meshcat`` as a recording with path, trace and reference;
    with ``out`` (a folder: OUT/meshcat.html, or a .html file) write its static page.

    ``diagram`` holds the `MultibodyPlant`, its `SceneGraph` and a `MeshcatVisualizer` of
    ``meshcat`` (e.g. the simulated loop's). ``t`` (K,), ``q`` (K, nq) (or the plant's
    state (K, nq + nv)) and ``theta`` (K,) are the logged run. ``path``: p(θ) as a
    function (with a ``domain``, or pass ``domain``) or samples (θ (M,), points (M, d));
    in ``space`` JOINT a configuration, in TASK the tool's position in the world axes
    ``output_axes`` (default the first d; the other coordinates are the trace's mean).
    The tool is the point ``tool_offset`` of the frame ``tool_frame`` (a name or a Frame).
    ``marker_radius`` (default 5 % of ``reach``), ``camera_target``, ``camera_direction``
    and ``reach`` (default: what holds the path, the trace and the bodies) place the view.
    Returns the written page, or None without ``out``.
    """
    from pydrake.geometry import MeshcatVisualizer, SceneGraph
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import BodyIndex

    space = PathSpace(space)
    plant = _only(diagram, MultibodyPlant, "MultibodyPlant")
    visualizer = _only(diagram, MeshcatVisualizer, "MeshcatVisualizer")
    scene_graph = _only(diagram, SceneGraph, "SceneGraph")
    frame = plant.GetFrameByName(tool_frame) if isinstance(tool_frame, str) else tool_frame
    nq = plant.num_positions()
    t, q, theta = (np.asarray(a, dtype=float) for a in (t, q, theta))
    if not (t.ndim == 1 and q.ndim == 2 and len(q) == len(t) == theta.size
            and q.shape[1] >= nq):
        raise ValueError(f"need t (K,), q (K, {nq}) or the state (K, nq + nv) and theta (K,), "
                         f"got {t.shape}, {q.shape}, {theta.shape}")
    q, theta = q[:, :nq], theta.reshape(-1)
    p, domain = _path_function(path, domain)
    point = np.asarray(tool_offset, dtype=float).reshape(3, 1)

    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    trace = _tool_positions(plant, plant_context, frame, point, q)
    times = frame_times(t[-1], fps)
    theta_frames = np.clip(np.interp(times, t, theta), *domain)
    th = np.linspace(*domain, 400)
    if space is PathSpace.JOINT:
        path_points = _tool_positions(plant, plant_context, frame, point, p(th))
        reference = _tool_positions(plant, plant_context, frame, point, p(theta_frames))
    else:
        path_points, reference = (_embed(p(s), output_axes, trace) for s in (th, theta_frames))

    # Replay q(t) into a recording: frame k shows time k / fps.
    meshcat.DeleteRecording()
    meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
    visualizer_context = visualizer.GetMyContextFromRoot(context)
    q_frames = _interp(times, t, q)
    bodies = []
    for k, qk in enumerate(q_frames):
        context.SetTime((k + 1e-6) / fps)
        plant.SetPositions(plant_context, qk)
        visualizer.ForcedPublish(visualizer_context)
        if k % max(1, len(times) // 20) == 0:
            bodies += [plant.EvalBodyPoseInWorld(plant_context, plant.get_body(
                BodyIndex(i))).translation() for i in range(plant.num_bodies())]
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    animation.set_autoplay(True)
    everything = np.hstack([path_points, trace, np.array(bodies).T])
    if reach is None and camera_target is not None:
        reach = float(np.max(np.linalg.norm(everything - np.reshape(camera_target, (3, 1)),
                                            axis=0)))
    if reach is None:
        lo, hi = everything.min(axis=1), everything.max(axis=1)
        reach = float(np.max(np.linalg.norm(everything - ((lo + hi) / 2)[:, None], axis=0)))
    radius = 0.05 * reach if marker_radius is None else marker_radius
    draw_playback(meshcat, animation, "/path_following", path_points, t, trace, reference,
                  radius)
    _translucent_fixed_bodies(meshcat, plant, scene_graph)
    frame_camera(meshcat, everything, camera_direction, camera_target, reach)
    meshcat.PublishRecording()
    if out is None:
        return None
    out = Path(out)
    out = out if out.suffix == ".html" else out / "meshcat.html"
    legend = [("path p(θ)" + (", its image" if space is PathSpace.JOINT else ""), DESIRED),
              ("tool", TRACED), ("reference p(θ(t))", REFERENCE)]
    return write_static_html(meshcat, out, legend, times, theta_frames, fps, title)


def _embed(points, output_axes, trace) -> np.ndarray:
    """3 x K world points of task-space points (K, d): column i on world axis
    ``output_axes[i]``, the other axes at the trace's mean."""
    points = np.asarray(points, dtype=float)
    d = points.shape[1]
    axes = tuple(range(d)) if output_axes is None else tuple(output_axes)
    if len(axes) != d or d > 3:
        raise ValueError(f"a task-space path of dimension {d} needs {d} output axes, "
                         f"got {axes}")
    out = np.repeat(trace.mean(axis=1)[:, None], len(points), axis=1)
    out[list(axes)] = points.T
    return out


# --------------------------------------------------------------------------- the car

def publish_car_run(meshcat, path, logs, fps: float = 30.0, out=None, title: str = ""):
    """Draw a car run (``logs`` with ``t``, ``x``, ``z``) in ``meshcat``; play it as an
    animation. The path's and the car's (x1, x2) lie in the world x-y plane; the car is a
    box turned by its heading x3. With ``out`` (a folder or a .html file) also the static
    page with legend, t and θ. Returns the animation (already set in ``meshcat``)."""
    t, x = np.asarray(logs["t"], dtype=float), np.asarray(logs["x"], dtype=float)
    p, domain = _path_function(path)
    times = frame_times(t[-1], fps)
    theta = np.clip(np.interp(times, t, np.asarray(logs["z"])[:, 0]), *domain)

    def ground(xy, height=0.0):
        return np.vstack([xy[:, 0], xy[:, 1], np.full(len(xy), height)])

    points = p(np.linspace(*domain, 600))
    meshcat.Delete("/car_run")
    animation = MeshcatAnimation(fps)
    draw_playback(meshcat, animation, "/car_run", ground(points), t, ground(x, 0.05),
                  ground(p(theta), 0.25), 0.4)
    meshcat.SetObject("/car_run/car", Box(1.6, 0.8, 0.5), Rgba(0.15, 0.4, 0.85, 1))
    states = _interp(times, t, x)
    for k, xk in enumerate(states):
        pose = RigidTransform(RotationMatrix.MakeZRotation(xk[2]), [xk[0], xk[1], 0.25])
        animation.SetTransform(k, "/car_run/car", pose)

    # Look down on the box around path and trace, tilted towards +x2.
    both = np.vstack([points[:, :2], x[:, :2]])
    lo, hi = both.min(axis=0), both.max(axis=0)
    half = max((hi[1] - lo[1]) / 2, (hi[0] - lo[0]) / 2 / 1.3)  # for windows wider than 1.3
    frame_camera(meshcat, ground(both), (0.0, -0.5, 1.0), np.r_[(lo + hi) / 2, 0.0],
                 1.15 / 1.2 * half)
    meshcat.SetAnimation(animation)
    if out is not None:
        out = Path(out)
        out = out if out.suffix == ".html" else out / "meshcat.html"
        write_static_html(meshcat, out, [("path p(θ)", DESIRED), ("trace of the car", TRACED),
                                         ("reference p(θ(t))", REFERENCE)],
                          times, theta, fps, title)
    return animation
