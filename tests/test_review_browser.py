"""The static review page in a real browser: headless Chromium loads it from a file://
URL with networking off and the screenshot shows the scene (the blue observed table,
the yellow cube twin, green and red candidates) over Meshcat's grey background.

Needs Debian's ``chromium`` (``tools/system_deps.sh --with-browser``); skipped without it.
One page load, about 6-7 s here."""

from __future__ import annotations

import os
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from drake_twin.viz import review
from viz_fixtures import make_episode, make_run

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed "
                                "(Debian package 'chromium'; tools/system_deps.sh --with-browser)")
W, H = 800, 600


def screenshot(page, out, tmp_path) -> np.ndarray:
    """RGB (H, W, 3) uint8 screenshot of ``page``, offline (no network use at all)."""
    profile = tmp_path / "profile"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
           "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",  # any fetch beyond the file fails
           f"--user-data-dir={profile}", f"--window-size={W},{H}", "--virtual-time-budget=3000",
           f"--screenshot={out}", page.as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=60, env={**os.environ, "HOME": str(tmp_path)})
    image = cv2.imread(str(out), cv2.IMREAD_COLOR)
    assert image is not None, f"Chromium wrote no screenshot to {out}"
    return image[:, :, ::-1]


def _fraction(image, lo, hi) -> float:
    """Share of pixels whose RGB lies in the box [lo, hi]."""
    return float(np.mean(np.all((image >= lo) & (image <= hi), axis=2)))


def test_review_page_shows_the_scene_in_chromium(tmp_path):
    run = make_run(tmp_path / "run", make_episode(tmp_path / "episode"))
    page = tmp_path / "review.html"
    review(run, html=page)
    image = screenshot(page, tmp_path / "review.png", tmp_path)
    assert image.shape == (H, W, 3)
    # Meshcat's background is a grey gradient: the top-left corner is near-neutral grey
    # (an error page or a blank canvas would be white or black).
    corner = image[5:40, 5:40].reshape(-1, 3).astype(int)
    assert np.ptp(corner, axis=1).max() < 20 and 60 < corner.mean() < 240
    # Colour boxes leave room for shading and the candidates' 50 % opacity. Measured here
    # (800x600) with the scene / an empty Meshcat page: blue table cloud 1.2 % / 0.005 %,
    # green candidate 0.08 % / 0, red 0.09 % / 0.0002 %, yellow cube + p=0.5 candidate
    # 0.14 % / 0.02 %; each threshold sits between the two.
    blue_table = _fraction(image, (0, 0, 120), (110, 130, 255))
    green_candidate = _fraction(image, (0, 120, 0), (130, 255, 110))
    red_candidate = _fraction(image, (120, 0, 0), (255, 90, 90))
    yellow = _fraction(image, (150, 130, 0), (255, 255, 90))
    assert blue_table > 5e-3, blue_table
    assert green_candidate > 3e-4, green_candidate
    assert red_candidate > 3e-4, red_candidate
    assert yellow > 8e-4, yellow
    # a rendered scene has many shades: 799 colours (RGB // 4) here, the empty page 180
    colours = len(np.unique(image.reshape(-1, 3) // 4, axis=0))
    assert colours > 400, colours
