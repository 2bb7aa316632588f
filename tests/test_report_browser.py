"""The report opened in headless Chromium: the screenshot shows the metrics table and the depth images rendered.

The predicted-depth panels embedded in the page are located in the screenshot by template matching (normalised
cross-correlation at the page's display size), so "rendered" means the browser decoded and drew those pixels.
"""

from __future__ import annotations

import base64
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from support.street_scene import scored_scene

from nightbench.report.html import PANEL_CSS_WIDTH, build_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (the set-up installs the Debian "
                                                           "package chromium when apt-get is available)")
HEADER_RGB = np.array([0x1F, 0x4E, 0x79])  # table.metrics th background


def screenshot(html: Path, png: Path, profile: Path) -> np.ndarray:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", f"--screenshot={png}", "--window-size=1280,2000", html.resolve().as_uri()]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert png.is_file(), f"chromium wrote no screenshot (rc {p.returncode}): {p.stderr[-2000:]}"
    return cv2.cvtColor(cv2.imread(str(png), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def depth_panels(html: Path) -> list[np.ndarray]:
    """The embedded predicted-depth panels (RGB), in page order."""
    text = html.read_text()
    out = []
    for chunk in text.split('<img class="panel" alt="')[1:]:
        alt, rest = chunk.split('"', 1)
        if alt.startswith("prediction"):
            src = rest.split('src="', 1)[1].split('"', 1)[0]
            data = base64.b64decode(src.split(",", 1)[1])
            out.append(cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
    return out


@pytest.mark.slow
def test_screenshot_shows_metrics_table_and_depth_images(tmp_path):
    s = scored_scene(tmp_path / "work")
    html = build_report(s["results"], out=tmp_path / "report.html", board=tmp_path / "board.csv", progress=False)
    shot = screenshot(html, tmp_path / "shot.png", tmp_path / "profile")
    assert shot.shape[:2] == (2000, 1280)
    assert shot.std() > 20  # not a blank page

    # the metrics table: its header row (dark blue band) and a text line per metric row below it
    header = np.all(np.abs(shot.astype(int) - HEADER_RGB) <= 3, axis=2)
    rows = np.nonzero(header.sum(axis=1) > 250)[0]  # also the 2 px rules under each h2, which share the colour
    runs_of_rows = np.split(rows, np.nonzero(np.diff(rows) != 1)[0] + 1)
    band = next((r for r in runs_of_rows if len(r) >= 15), None)
    assert band is not None, "metrics table header not rendered"
    top = band[0]
    cols = np.nonzero(header[top + 2])[0]
    x0, x1 = cols.min(), cols.max()
    assert 250 < x1 - x0 < 800  # a table, not a page-wide rule
    below = shot[band[-1] + 1: band[-1] + 400, x0:x1].astype(int)
    dark_rows = (below.max(axis=2) < 120).sum(axis=1) > 3  # rows with text pixels
    runs = np.count_nonzero(np.diff(dark_rows.astype(int)) == 1)
    assert runs >= 9, f"expected nine metric rows of text under the header, saw {runs}"

    # every predicted-depth panel is found in the screenshot, below the table, at the page's display size
    panels = depth_panels(html)
    assert len(panels) == 3
    grey = cv2.cvtColor(shot, cv2.COLOR_RGB2GRAY).astype(np.float32)
    found = []
    for panel in panels:
        h = int(round(panel.shape[0] * PANEL_CSS_WIDTH / panel.shape[1]))
        small = cv2.resize(panel, (PANEL_CSS_WIDTH, h), interpolation=cv2.INTER_AREA)
        tmpl = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float32)
        score = cv2.matchTemplate(grey, tmpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, (x, y) = cv2.minMaxLoc(score)
        assert best > 0.9, f"depth panel not found in the screenshot (best correlation {best:.3f})"
        region = shot[y:y + h, x:x + PANEL_CSS_WIDTH].astype(int)
        assert np.abs(region - small.astype(int)).mean() < 12  # the colours too, not only the structure
        found.append((y, x))
    ys = [y for y, _ in found]
    assert ys == sorted(ys) and ys[0] > top  # best, median, worst under the metrics table
    # the depth colour map is visibly there: saturated colours, not a grey page
    region = shot[ys[0]:ys[0] + 100, found[0][1]:found[0][1] + PANEL_CSS_WIDTH].astype(int)
    assert (region.max(axis=2) - region.min(axis=2) > 40).mean() > 0.2
