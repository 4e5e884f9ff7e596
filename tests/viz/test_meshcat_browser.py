"""The robot's static MeshCat recording renders in a real browser (headless Chromium).

A short closed loop of the robot scenario writes OUT/meshcat.html; Chromium opens it
with software WebGL and takes a screenshot, in which the arm's links must show in
their URDF colours. The same check on a blank page must fail.
"""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from drake_mpfc.plants.two_link_arm import two_link_arm_urdf_path

pytestmark = pytest.mark.browser

MIN_PIXELS = 300
"""Pixels of each link's colour a rendered arm shows (about 3000 at 1000 x 700)."""
MIN_STD = 0.02
"""Spread of the grey levels: MeshCat's background alone is a gradient (std ~0.14)."""


def link_colours() -> dict[str, np.ndarray]:
    """RGB of the first visual of link1 and link2, from the URDF's materials."""
    root = ET.parse(two_link_arm_urdf_path()).getroot()
    materials = {m.get("name"): m.find("color") for m in root.findall("material")}
    colours = {}
    for name in ("link1", "link2"):
        material = root.find(f"link[@name='{name}']/visual/material").get("name")
        colours[name] = np.array(materials[material].get("rgba").split(), float)[:3]
    return colours


def scene_rendered(stats) -> bool:
    return stats["std"] > MIN_STD and min(stats["link1"], stats["link2"]) > MIN_PIXELS


def test_urdf_links_have_distinct_saturated_colours(colour_pixels):
    """The check needs the two links' colours to be told apart from each other and grey."""
    from matplotlib.colors import rgb_to_hsv

    c = link_colours()
    h1, h2 = rgb_to_hsv(c["link1"]), rgb_to_hsv(c["link2"])
    assert min(h1[1], h2[1]) > 0.5
    assert abs(h1[0] - h2[0]) > 4 * colour_pixels.hue_tolerance


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from drake_mpfc.scenarios.robot_mpfc import Config, run

    out = tmp_path_factory.mktemp("robot_mpfc")
    run(Config(duration=0.2), out_dir=out, progress=False)
    return out / "meshcat.html"


def test_recording_shows_the_arm_in_its_urdf_colours(recording, screenshot, colour_pixels):
    png = screenshot(recording)
    stats = colour_pixels(png, link_colours())
    assert scene_rendered(stats), f"the arm did not render: {stats} ({png})"


def test_blank_page_fails_the_check(tmp_path, screenshot, colour_pixels):
    page = tmp_path / "blank.html"
    page.write_text("<!DOCTYPE html><html><body></body></html>")
    stats = colour_pixels(screenshot(page), link_colours())
    assert stats["link1"] == stats["link2"] == 0
    assert not scene_rendered(stats)
