"""Fixtures shared by test modules of different folders; headless Chromium for the MeshCat
pages (a screenshot and the pixels of a colour)."""

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_mpfc.design.followability import (
    ExactPathFollowingInputs,
    augmented_system,
    relative_degree,
)
from drake_mpfc.plants.ship import ShipModel
from drake_mpfc.thesis.ship import ShipPathFollowing, ship_system


@pytest.fixture(scope="session")
def ship():
    """The ship analysis: closed form (Section 4.3.2) and the general symbolic one."""
    analysis = ShipPathFollowing()
    aug = augmented_system(ship_system(ShipModel()), analysis.path)
    return analysis, aug, relative_degree(aug), ExactPathFollowingInputs(aug)


ROBOT_PEER = Path(__file__).resolve().parents[1] / "benchmarks" / "peers" / "robot_ipopt.py"


@pytest.fixture(scope="session")
def robot_peer():
    """benchmarks/peers/robot_ipopt.py as a module: the robot's OCP of Section 5.2.2 on
    our core (`robot_problem`) and its CasADi + Ipopt formulation."""
    pytest.importorskip("casadi")
    spec = importlib.util.spec_from_file_location("robot_ipopt_peer", ROBOT_PEER)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def documented_metrics(tmp_path):
    """Check a scenario run's metrics.json against the scenario's `METRICS` registry:
    every key written is documented, every documented key (but the optional ones) is
    written."""
    from drake_mpfc.scenarios.base import read_metrics, undocumented_metrics, write_metrics

    def check(module, metrics):
        written = read_metrics(write_metrics(metrics, tmp_path / "metrics").parent)
        extra, missing = undocumented_metrics(written, module.METRICS,
                                              getattr(module, "OPTIONAL_METRICS", ()))
        assert extra == [], f"{module.__name__}: keys written but not in METRICS"
        assert missing == [], f"{module.__name__}: keys in METRICS not written"

    return check


CHROMIUM = next(filter(None, map(shutil.which, ("chromium", "chromium-browser"))), None)

HUE_TOLERANCE = 15.0 / 360.0
"""Shading and sRGB conversion move a colour's hue by a few degrees."""


def take_screenshot(url: str, png, profile, attempts: int = 2, timeout: float = 25.0):
    """Headless Chromium screenshot of ``url`` after 8 s of virtual time.

    Chromium occasionally never returns in headless mode; its process group is then
    killed and the screenshot taken again.
    """
    cmd = [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
           "--enable-unsafe-swiftshader", "--window-size=1000,700", "--hide-scrollbars",
           "--virtual-time-budget=8000", f"--user-data-dir={profile}", f"--screenshot={png}",
           url]
    err = b""
    for _ in range(attempts):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
            continue
        if proc.returncode == 0 and png.exists():
            return png
    raise RuntimeError(f"chromium gave no screenshot of {url}:\n"
                       + err.decode(errors="replace")[-2000:])


def count_colours(png, colours: dict, region=None) -> dict:
    """Pixels near each colour ({name: RGB}: hue, saturation, brightness) and the spread
    ``std`` of the grey levels; ``region``: (rows, columns) slices of the image to count
    in (default all)."""
    from matplotlib.colors import rgb_to_hsv
    from matplotlib.image import imread

    rgb = imread(png)[..., :3].astype(float)
    if region is not None:
        rgb = rgb[region[0], region[1]]
    hsv = rgb_to_hsv(rgb)
    stats = {"std": float(rgb.mean(axis=-1).std())}
    for name, colour in colours.items():
        ref = rgb_to_hsv(np.asarray(colour, dtype=float))
        dh = np.abs(hsv[..., 0] - ref[0])
        near = ((np.minimum(dh, 1.0 - dh) < HUE_TOLERANCE) & (hsv[..., 1] > 0.6 * ref[1])
                & (hsv[..., 2] > 0.3))
        stats[name] = int(near.sum())
    return stats


@pytest.fixture
def screenshot(tmp_path):
    """``screenshot(page, timeout=25) -> png``: the page in headless Chromium (skips
    without it); a heavy page (a robot's meshes) on a loaded machine needs a longer
    ``timeout`` per attempt [s]."""
    if CHROMIUM is None:
        pytest.skip("headless Chromium not found on PATH (Debian package `chromium`, "
                    "installed by `make system-deps`)")

    def shoot(page, timeout: float = 25.0):
        return take_screenshot(page.as_uri(), tmp_path / f"{page.stem}.png", tmp_path / "profile",
                               timeout=timeout)

    return shoot


@pytest.fixture
def colour_pixels():
    """``colour_pixels(png, {name: RGB}) -> {name: pixels, "std": grey spread}``;
    ``colour_pixels.hue_tolerance`` is the hue distance counted as the same colour."""
    count_colours.hue_tolerance = HUE_TOLERANCE
    return count_colours
