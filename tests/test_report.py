"""`nightbench report`: a self-contained HTML page built from real `nightbench eval` output on an analytic scene."""

from __future__ import annotations

import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.street_scene import scored_scene, write_predictions

from nightbench.errors import NightbenchError
from nightbench.leaderboard.board import add_result
from nightbench.report.frames import select_samples
from nightbench.report.html import build_report

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    return scored_scene(tmp_path_factory.mktemp("report"))


class Page(HTMLParser):
    """Collects img sources, table rows (cell texts, row class), frame ids and any external references."""

    def __init__(self):
        super().__init__()
        self.imgs: list[dict] = []
        self.rows: list[tuple[str | None, list[str]]] = []
        self.frames: list[str] = []
        self.external: list[str] = []
        self._row: list[str] | None = None
        self._row_cls = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k in ("src", "href"):
            if k in a and not a[k].startswith("data:"):
                self.external.append(a[k])
        if tag == "img":
            self.imgs.append(a)
        if tag == "div" and (a.get("id") or "").startswith("frame-"):
            self.frames.append(a["id"][len("frame-"):])
        if tag == "tr":
            self._row, self._row_cls = [], a.get("class")
        if tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        if tag == "tr" and self._row is not None:
            self.rows.append((self._row_cls, self._row))
            self._row = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def parse(path: Path) -> Page:
    p = Page()
    p.feed(path.read_text())
    return p


def test_report_is_self_contained_and_shows_metrics_samples_plots_and_board(scored, tmp_path):
    board = tmp_path / "board.csv"
    add_result(scored["results"] / "results.json", "analytic+noise", board)
    out = build_report(scored["results"], out=tmp_path / "r.html", board=board, progress=False)
    page = parse(out)
    res = scored["res"]
    assert page.external == []  # every image is embedded: readable offline
    # metrics table: every metric with its value and CI, as results.json holds them
    rows = {r[1][0].split()[-1]: r[1] for r in page.rows if r[1] and len(r[1]) == 4 and r[1][0] != "metric"}
    for m in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "silog", "log10"):
        lo, hi = res["ci95"][m]
        assert rows[m][1] == f"{res['metrics'][m]:.4f}" and rows[m][2] == f"[{lo:.4f}, {hi:.4f}]"
    text = out.read_text()
    assert res["dataset"]["manifest_hash"] in text and res["protocol"]["name"] in text
    # best / median / worst by AbsRel, recomputed here from per_image.csv
    per = pd.read_csv(scored["results"] / "per_image.csv", dtype={"id": str}).sort_values("abs_rel")
    expected = [per["id"].iloc[0], per["id"].iloc[(len(per) - 1) // 2], per["id"].iloc[-1]]
    assert page.frames == ["best", "median", "worst"]
    for role, fid in zip(("best", "median", "worst"), expected):
        assert re.search(rf'id="frame-{role}"><h3>{role}: <code>{re.escape(fid)}</code>', text)
    # 5 panels per frame, 2 colour bars, 3 plots; all decodable images
    assert len(page.imgs) == 3 * 5 + 2 + 3
    import base64

    import cv2
    for img in page.imgs:
        data = base64.b64decode(img["src"].split(",", 1)[1])
        assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) is not None, img["alt"]
    # leaderboard of this dataset + protocol: the paper's ns-night rows as references, this result highlighted
    lb = [r for r in page.rows if r[0] in ("published", "this")]
    assert any(c == "RNW" for cls, cells in lb if cls == "published" for c in cells)
    this = [cells for cls, cells in lb if cls == "this"]
    assert len(this) == 1 and this[0][1] == "analytic+noise" and this[0][0] == "1"
    assert not any("rc-night" in cells for _, cells in page.rows)


def test_sample_selection_best_median_worst():
    from nightbench.metrics.results import PerImage, PerImageRow

    def per(values):
        return PerImage(Path("per_image.csv"), [PerImageRow(i, None if np.isnan(v) else {"abs_rel": v}, 1, 1.0, 0.0)
                                                for i, v in values])

    rows = list(zip("abcdef", [0.3, 0.1, np.nan, 0.2, 0.5, 0.4]))
    # five scored values sorted: 0.1 b, 0.2 d, 0.3 a, 0.4 f, 0.5 e -> median is the third, 'a'; NaN is skipped
    assert select_samples(per(rows)) == [("best", "b"), ("median", "a"), ("worst", "e")]
    assert select_samples(per(rows[:2])) == [("best", "b"), ("worst", "a")]
    assert select_samples(per(rows[2:3])) == []


def test_report_refuses_other_predictions_and_other_data(scored, tmp_path):
    other = tmp_path / "other_pred"
    write_predictions(other, scored["scene"], scale=0.5)
    # same shapes, different noise -> different AbsRel per image than eval scored
    for f in other.glob("*.npy"):
        a = np.load(f)
        np.save(f, (a * np.linspace(0.5, 1.5, a.shape[1])[None, :]).astype(np.float32))
    with pytest.raises(NightbenchError, match="not the predictions that were scored"):
        build_report(scored["results"], pred=other, out=tmp_path / "x.html", board=tmp_path / "b.csv",
                     progress=False)
    assert not (tmp_path / "x.html").exists()
    with pytest.raises(NightbenchError, match="not found"):
        build_report(scored["results"], dataset_dir=tmp_path / "missing", out=tmp_path / "x.html", progress=False)
    import shutil

    changed = tmp_path / "changed"
    shutil.copytree(scored["dataset"], changed)
    meta = (changed / "dataset.json").read_text().replace(scored["res"]["dataset"]["manifest_hash"], "0" * 64)
    (changed / "dataset.json").write_text(meta)
    with pytest.raises(NightbenchError, match="differs from the one scored"):
        build_report(scored["results"], dataset_dir=changed, out=tmp_path / "x.html", progress=False)


def test_report_with_stacked_disparity_predictions_and_an_image_without_valid_gt(tmp_path):
    s = scored_scene(tmp_path, stacked=True, n=4, empty_gt=1, pred_type="disparity", protocol="md4all-nuscenes")
    assert s["res"]["counts"]["images_without_valid_gt"] == 1
    out = build_report(s["results"], out=tmp_path / "r.html", board=tmp_path / "b.csv", progress=False)
    text = out.read_text()
    empty_id = s["scene"]["ids"][1]
    assert "1 image(s) without a valid GT pixel were excluded" in text and empty_id in text
    page = parse(out)
    assert page.frames == ["best", "median", "worst"]
    assert f"<code>{empty_id}</code> —" not in text  # never sampled as a frame
    assert "per-image AbsRel" in text


def test_report_cli_and_subprocess(scored, tmp_path):
    out = tmp_path / "cli.html"
    r = CliRunner().invoke(cli, ["report", str(scored["results"]), "--out", str(out), "--board",
                                 str(tmp_path / "none.csv"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert f"wrote {out}" in r.output and out.stat().st_size > 10_000
    r = CliRunner().invoke(cli, ["report", str(tmp_path / "nothing"), "--out", str(out)])
    assert r.exit_code == 2 and r.output.startswith("error: ") and "Traceback" not in r.output
    out2 = tmp_path / "sub.html"
    p = subprocess.run([sys.executable, "-m", "nightbench.cli.main", "report", str(scored["results"]), "--dataset",
                        str(scored["dataset"]), "--pred", str(scored["pred"]), "--out", str(out2), "--board",
                        str(tmp_path / "none.csv")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "report frames" in p.stderr  # the progress bar goes to stderr
    assert parse(out2).frames == ["best", "median", "worst"]


def test_robotcar_report_shows_the_protocol_crop(tmp_path):
    """RobotCar frames are stored 1280x960; rnw-robotcar scores the centre 1152x640 crop, and the panels show it."""
    s = scored_scene(tmp_path, protocol="rnw-robotcar", n=3, w=1280, h=960, kind="robotcar", name="rc-night",
                     density=0.01)
    out = build_report(s["results"], out=tmp_path / "rc.html", board=tmp_path / "b.csv", progress=False)
    page = parse(out)
    import base64

    import cv2
    panel = next(i for i in page.imgs if i.get("class") == "panel")
    img = cv2.imdecode(np.frombuffer(base64.b64decode(panel["src"].split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[:2] == (267, 480)  # 1152x640 shown 480 wide
    assert "centre 1152x640" in out.read_text()
