"""A user's own loops drawn by `plot_loop` and played back by MeshCat, without scenario code.

The car of examples/custom_path.py (a spline through the user's waypoints) is logged by
`LogLoop`; its figures must hold the logged signals, its MeshCat page must render the
car, the path and the trace in headless Chromium. `plot_loop` is also checked on plain
arrays of a 2-D output with a real-time iteration's two phases, and the playback's
trace on the frames it is shown from. (The arm of the README's own loop: tests/test_readme.py.)
"""

import runpy
from pathlib import Path

import numpy as np
import pytest

from drake_mpfc.viz import plot_loop
from drake_mpfc.viz.loop_plots import FIGURES
from drake_mpfc.viz.meshcat import DESIRED, TRACED, draw_playback, frame_times

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    out = tmp_path_factory.mktemp("custom_path")
    main = runpy.run_path(str(EXAMPLES / "custom_path.py"), run_name="custom_path")["main"]
    return main(["--duration", "1.0", "--out", str(out)]), out


def test_the_users_loop_is_logged_on_one_time_grid(car):
    run, _ = car
    logs, path = run["logs"], run["path"]
    t = logs["t"]
    np.testing.assert_allclose(np.diff(t), 0.05, atol=1e-12)  # the controller's period δ
    assert t[-1] == pytest.approx(1.0) and len(logs["sample_t"]) == 20
    for key in ("x", "z", "u", "v", "y", "reference", "path_error"):
        assert len(logs[key]) == len(t), key
    # the car's output is its state; the reference and the error follow from the path
    np.testing.assert_allclose(logs["y"], logs["x"])
    np.testing.assert_allclose(logs["reference"], path(logs["z"][:, 0]))
    np.testing.assert_allclose(logs["path_error"],
                               np.linalg.norm(logs["x"] - path(logs["z"][:, 0]), axis=1))
    np.testing.assert_allclose(logs["x"][0], [-20.0, 1.0, 0.0])  # the car's initial state
    assert logs["path_error"][-1] < 0.5 * logs["path_error"][0]
    np.testing.assert_allclose(logs["sample_z"][0], logs["z"][0])  # measured at t0


def test_the_users_figures_hold_the_logged_signals(car):
    run, out = car
    logs = run["logs"]
    assert sorted(p.name for p in out.glob("loop_*.png")) == sorted(
        f"loop_{k}.png" for k in FIGURES)
    figures = plot_loop(logs, input_bounds=([0.0, -0.63], [6.0, 0.63]))
    assert list(figures) == list(FIGURES)
    (ax,) = figures["path"].axes  # a 3-D output: each y_i and p_i(θ(t)) against t
    lines = ax.get_lines()
    assert len(lines) == 2 * 3
    np.testing.assert_allclose(lines[0].get_ydata(), logs["y"][:, 0])
    np.testing.assert_allclose(lines[1].get_ydata(), logs["reference"][:, 0])
    (ax,) = figures["path_error"].axes
    assert ax.get_yscale() == "log"
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), logs["path_error"])
    ax_u, ax_v = figures["inputs"].axes
    steps, bounds = ax_u.get_lines()[:2], ax_u.get_lines()[2:]
    np.testing.assert_allclose(steps[1].get_ydata(), logs["sample_u"][:, 1])
    assert sorted(b.get_ydata()[0] for b in bounds) == [-0.63, 0.0, 0.63, 6.0]
    assert len(ax_v.get_lines()) == 1  # no bounds given for v
    (ax,) = figures["solver"].axes  # the SQP's first QP prepared: both phases
    assert [line.get_label() for line in ax.get_lines()] == ["feedback", "preparation"]


def test_the_users_car_page_renders_car_path_and_trace(car, screenshot, colour_pixels):
    _, out = car
    page = out / "meshcat.html"
    html = page.read_text()
    assert "trace of the car" in html and "mpfc-clock" in html
    png = screenshot(page)
    colours = {"car": (0.15, 0.4, 0.85), "path": (DESIRED.r(), DESIRED.g(), DESIRED.b()),
               "trace": (TRACED.r(), TRACED.g(), TRACED.b())}
    scene = colour_pixels(png, colours, (slice(140, None), slice(None)))  # below the legend
    assert scene["car"] > 200 and scene["path"] > 100 and scene["trace"] > 50, scene


test_the_users_car_page_renders_car_path_and_trace = pytest.mark.browser(
    test_the_users_car_page_renders_car_path_and_trace)


def test_plot_loop_of_a_planar_output_and_a_real_time_iteration():
    """Plain arrays in: the path in its plane, feedback and preparation apart."""
    t = np.linspace(0.0, 1.0, 11)
    y = np.column_stack([np.cos(t), np.sin(t)])
    logs = {"t": t, "y": y, "reference": y, "path_error": np.full(11, 1e-3),
            "z": np.column_stack([t - 1.0, np.ones(11)]), "sample_t": t[:-1],
            "sample_u": np.zeros((10, 2)), "sample_v": np.zeros((10, 1)),
            "solve_ms": np.full(10, 2.0), "preparation_ms": np.full(10, 3.0)}
    samples = np.column_stack([np.cos(t - 1), np.sin(t - 1)])
    figures = plot_loop(logs, samples, period=0.1)
    (ax,) = figures["path"].axes
    path, output = ax.get_lines()[:2]
    np.testing.assert_allclose(path.get_xydata(), samples)
    np.testing.assert_allclose(output.get_xydata(), y)
    (ax,) = figures["path_state"].axes
    assert [line.get_label() for line in ax.get_lines()] == ["θ", "θ'"]
    (ax,) = figures["solver"].axes
    assert [line.get_label() for line in ax.get_lines()] == ["feedback", "preparation", "δ"]
    with pytest.raises(KeyError, match="path_error"):
        plot_loop({k: v for k, v in logs.items() if k != "path_error"})


class _Recorder:
    """Stands in for Meshcat and MeshcatAnimation: records what is drawn and keyed."""

    def __init__(self, fps):
        self.fps, self.lines, self.keys = fps, {}, []

    def frames_per_second(self):
        return self.fps

    def SetLine(self, path, points, *args):
        self.lines[path] = np.asarray(points)

    def SetProperty(self, *args):
        self.keys.append(args)

    def SetObject(self, *args):
        pass

    def SetTransform(self, *args):
        pass


def test_the_trace_grows_each_piece_shown_from_its_first_frame():
    fps, t = 10.0, np.linspace(0.0, 2.0, 81)
    trace = np.vstack([t, np.sin(t), np.zeros_like(t)])
    frames = frame_times(t[-1], fps)
    assert frames[-1] == pytest.approx(2.0) and len(frames) == 21
    rec = _Recorder(fps)
    draw_playback(rec, rec, "/run", trace, t, trace, np.zeros((3, len(frames))), 0.1)
    pieces = sorted((p for p in rec.lines if "/trace/" in p), key=lambda p: int(p.split("/")[-1]))
    # every logged point is in a piece; consecutive pieces share their joint
    drawn = np.hstack([rec.lines[p] for p in pieces])
    assert set(map(tuple, trace.T)) == set(map(tuple, drawn.T))
    keys = [k for k in rec.keys if len(k) == 4 and k[2] == "visible"]  # (frame, path, ...)
    shown = {path: frame for frame, path, _, value in keys if value}
    hidden = {path for frame, path, _, value in keys if not value and frame == 0}
    for piece in pieces[1:]:
        joint, first = rec.lines[piece][0, :2]  # times (x = t) of its joint and first point
        assert piece in hidden  # hidden at frame 0, shown from the frame that reaches it
        assert joint - 1e-9 <= shown[piece] / fps <= first + 1e-9
    assert pieces[0] not in hidden  # the start is there from the first frame
    assert len(pieces) == len(frames) - 1  # fewer frames than TRACE_SEGMENTS: one a frame


def test_a_joint_space_playback_of_plain_arrays_shows_t_and_theta_per_frame(tmp_path):
    """No loop at all: q(t) along a joint-space path, replayed and written with its clock."""
    import json
    import re

    from pydrake.geometry import Meshcat
    from pydrake.systems.framework import DiagramBuilder

    from drake_mpfc.paths import FunctionPath
    from drake_mpfc.plants import AddTwoLinkArm
    from drake_mpfc.viz import export_robot_recording

    meshcat = Meshcat()
    builder = DiagramBuilder()
    AddTwoLinkArm(builder, meshcat=meshcat)
    diagram = builder.Build()
    path = FunctionPath(lambda th: (th, 0.5 + 0 * th), (-1.0, 0.0), dim=2, name="q path")
    t = np.linspace(0.0, 0.5, 26)
    theta = -1.0 + t
    q = np.column_stack([theta, np.full_like(t, 0.5)])  # on the path
    page = export_robot_recording(meshcat, diagram, t, q, theta, path, tmp_path, fps=20.0,
                                  space="joint")
    assert page == tmp_path / "meshcat.html"
    html = page.read_text()
    T, TH = (json.loads(m) for m in re.search(
        r"const T = (\[.*?\]);\s*const TH = (\[.*?\]);", html).groups())
    np.testing.assert_allclose(T, np.arange(11) / 20.0)
    np.testing.assert_allclose(TH, -1.0 + np.arange(11) / 20.0, atol=1e-5)
    assert "path p(θ), its image" in html
    assert all(meshcat.HasPath(p) for p in ("/path_following/path", "/path_following/trace/1",
                                            "/path_following/reference"))
    with pytest.raises(ValueError, match=r"need t \(K,\), q \(K, 2\)"):
        export_robot_recording(meshcat, diagram, t, q[:, :1], theta, path)
    with pytest.raises(ValueError, match="not a valid PathSpace"):
        export_robot_recording(meshcat, diagram, t, q, theta, path, space="tool")
