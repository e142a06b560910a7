"""Recordings open on the robot: a headless-Chromium screenshot of recording.html shows the
robot and its workspace, not a wall or a far-away side view (slow; needs Debian's chromium)."""
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from app import main

CHROMIUM = shutil.which("chromium")
pytestmark = [pytest.mark.slow, pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium")]


def screenshot(html, png):
    subprocess.run([CHROMIUM, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader",
                    "--disable-background-networking", "--disable-component-update", "--no-first-run",
                    "--window-size=1280,800", "--virtual-time-budget=20000", f"--screenshot={png}",
                    f"file://{html}"], check=True, capture_output=True, timeout=120)
    return np.asarray(Image.open(png).convert("RGB")).astype(float)


def busy_fraction(rgb) -> float:
    """Fraction of pixels that are neither Meshcat's grey background nor its floor grid:
    saturated or dark pixels (robot, furniture, objects)."""
    saturation = rgb.max(axis=2) - rgb.min(axis=2)
    return float(np.mean((saturation > 40) | (rgb.mean(axis=2) < 60)))


def test_a_g1_recording_opens_on_the_robot_and_the_table(tmp_path):
    assert main(["run", "g1/grasp_lift", "--duration", "0.2", "--label", "grasp and lift a wooden block",
                 "--record", str(tmp_path)]) == 0
    # side-on or twice as far: 0.04-0.05
    assert busy_fraction(screenshot(tmp_path / "recording.html", tmp_path / "view.png")) > 0.07


def test_a_fetch_recording_opens_on_the_whole_home(tmp_path):
    main(["run", "fetch/test_home", "--max-steps", "1", "--record", str(tmp_path)])
    # side-on or twice as far: 0.04-0.05
    assert busy_fraction(screenshot(tmp_path / "recording.html", tmp_path / "view.png")) > 0.07
