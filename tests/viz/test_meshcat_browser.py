"""The robot's static MeshCat recording renders in a real browser (headless Chromium).

A short closed loop of the robot scenario writes OUT/meshcat.html; Chromium opens it
with software WebGL and takes a screenshot, in which the arm's links must show in
their URDF colours. The same check on a blank page must fail.
"""

import os
import shutil
import signal
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from drake_mpfc.plants.two_link_arm import two_link_arm_urdf_path

pytestmark = pytest.mark.browser

CHROMIUM = next(filter(None, map(shutil.which, ("chromium", "chromium-browser"))), None)
requires_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not found on PATH (Debian package `chromium`, "
                             "installed by `make system-deps`)")

MIN_PIXELS = 300
"""Pixels of each link's colour a rendered arm shows (about 3000 at 1000 x 700)."""
MIN_STD = 0.02
"""Spread of the grey levels: MeshCat's background alone is a gradient (std ~0.14)."""
HUE_TOLERANCE = 15.0 / 360.0
"""Shading and sRGB conversion move a link's hue by a few degrees."""


def link_colours() -> dict[str, np.ndarray]:
    """RGB of the first visual of link1 and link2, from the URDF's materials."""
    root = ET.parse(two_link_arm_urdf_path()).getroot()
    materials = {m.get("name"): m.find("color") for m in root.findall("material")}
    colours = {}
    for name in ("link1", "link2"):
        material = root.find(f"link[@name='{name}']/visual/material").get("name")
        colours[name] = np.array(materials[material].get("rgba").split(), float)[:3]
    return colours


def screenshot(url: str, png, profile, attempts: int = 2, timeout: float = 25.0):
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


def image_stats(png) -> dict:
    """Pixels near each link's colour (hue, saturation, brightness) and the grey spread."""
    from matplotlib.colors import rgb_to_hsv
    from matplotlib.image import imread

    rgb = imread(png)[..., :3].astype(float)
    hsv = rgb_to_hsv(rgb)
    stats = {"std": float(rgb.mean(axis=-1).std())}
    for name, colour in link_colours().items():
        ref = rgb_to_hsv(colour)
        dh = np.abs(hsv[..., 0] - ref[0])
        near = ((np.minimum(dh, 1.0 - dh) < HUE_TOLERANCE) & (hsv[..., 1] > 0.6 * ref[1])
                & (hsv[..., 2] > 0.3))
        stats[name] = int(near.sum())
    return stats


def scene_rendered(stats) -> bool:
    return stats["std"] > MIN_STD and min(stats["link1"], stats["link2"]) > MIN_PIXELS


def test_urdf_links_have_distinct_saturated_colours():
    """The check needs the two links' colours to be told apart from each other and grey."""
    from matplotlib.colors import rgb_to_hsv

    c = link_colours()
    h1, h2 = rgb_to_hsv(c["link1"]), rgb_to_hsv(c["link2"])
    assert min(h1[1], h2[1]) > 0.5
    assert abs(h1[0] - h2[0]) > 4 * HUE_TOLERANCE


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from drake_mpfc.scenarios.robot_mpfc import Config, run

    out = tmp_path_factory.mktemp("robot_mpfc")
    run(Config(duration=0.2), out_dir=out, progress=False)
    return out / "meshcat.html"


@requires_chromium
def test_recording_shows_the_arm_in_its_urdf_colours(recording, tmp_path):
    png = screenshot(recording.as_uri(), tmp_path / "scene.png", tmp_path / "profile")
    stats = image_stats(png)
    assert scene_rendered(stats), f"the arm did not render: {stats} ({png})"


@requires_chromium
def test_blank_page_fails_the_check(tmp_path):
    page = tmp_path / "blank.html"
    page.write_text("<!DOCTYPE html><html><body></body></html>")
    stats = image_stats(screenshot(page.as_uri(), tmp_path / "blank.png", tmp_path / "profile"))
    assert stats["link1"] == stats["link2"] == 0
    assert not scene_rendered(stats)
