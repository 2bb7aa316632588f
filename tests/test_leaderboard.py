"""Leaderboard: add/show/export, the ranking rule, the cross-protocol refusal, bad input, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from html.parser import HTMLParser
from io import StringIO
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.errors import NightbenchError
from nightbench.leaderboard.board import add_result, all_rows, boards, load_board, rank, select
from nightbench.leaderboard.published import published_rows
from nightbench.leaderboard.render import display_frame, render, render_text

REPO = Path(__file__).resolve().parents[1]
RC_PROTOCOL = {"name": "rnw-robotcar@1", "gt_crop": {"width": 1152, "height": 640}, "resize": "nearest",
               "min_depth": 1e-5, "max_depth": 40.0, "scaling": "median", "clip": True, "aggregation": "mean"}
STEPS_PROTOCOL = dict(RC_PROTOCOL, name="steps-robotcar@1", max_depth=60.0)


def make_results(out: Path, abs_rel: float, *, dataset: str = "rc-night", manifest: str = "a" * 64,
                 protocol: dict | None = None, a1: float = 0.8) -> Path:
    """A results.json following the documented schema (what `nightbench eval` writes)."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = {"abs_rel": abs_rel, "sq_rel": abs_rel * 4, "rmse": abs_rel * 20, "rmse_log": abs_rel * 1.3,
               "a1": a1, "a2": min(1.0, a1 + 0.1), "a3": min(1.0, a1 + 0.15), "silog": abs_rel * 100,
               "log10": abs_rel / 2}
    res = {"format": "nightbench-results", "format_version": 1, "nightbench_version": "0.1.0",
           "provenance": {"tool": "nightbench eval"}, "protocol": protocol or RC_PROTOCOL,
           "dataset": {"name": dataset, "kind": "robotcar", "layout": "nightbench", "root": str(out),
                       "manifest_hash": manifest},
           "split": "test", "predictions": {"path": str(out / "pred"), "sha256": "b" * 64, "type": "depth"},
           "counts": {"images": 7, "images_without_valid_gt": 0, "valid_pixels": 1234},
           "metrics": metrics, "ci95": {m: [v * 0.9, v * 1.1] for m, v in metrics.items()},
           "by_depth_range": [], "by_darkness": []}
    (out / "results.json").write_text(json.dumps(res))
    return out / "results.json"


@pytest.fixture
def board(tmp_path: Path) -> Path:
    return tmp_path / "board.csv"


def test_add_writes_a_row_with_identity_hashes_and_source_user(tmp_path, board):
    res = make_results(tmp_path / "r1", 0.2)
    row = add_result(res, "MyNet", board)
    df = load_board(board)
    assert len(df) == 1
    got = df.iloc[0]
    assert (got["dataset"], got["protocol"], got["method"], got["source"]) == ("rc-night", "rnw-robotcar@1",
                                                                                "MyNet", "user")
    assert got["abs_rel"] == pytest.approx(0.2) and got["rmse"] == pytest.approx(4.0)
    assert got["manifest_hash"] == "a" * 64 and got["predictions_sha256"] == "b" * 64
    assert len(got["results_sha256"]) == 64 and got["results_sha256"] == row["results_sha256"]
    assert json.loads(got["ci95"])["abs_rel"] == pytest.approx([0.18, 0.22])
    assert json.loads(got["protocol_definition"])["max_depth"] == 40.0
    assert got["images"] == "7"


def test_ranking_within_board_lower_better_and_delta_higher_better(tmp_path, board):
    for name, ar, a1 in [("B", 0.30, 0.9), ("A", 0.10, 0.7), ("C", 0.20, 0.8)]:
        add_result(make_results(tmp_path / name, ar, a1=a1), name, board)
    df = select(all_rows(board, published="none"), dataset="rc-night", protocol="rnw-robotcar@1")
    by_abs = rank(df, "abs_rel")
    assert list(by_abs["method"]) == ["A", "C", "B"] and list(by_abs["rank"]) == [1, 2, 3]
    by_a1 = rank(df, "a1")
    assert list(by_a1["method"]) == ["B", "C", "A"] and list(by_a1["rank"]) == [1, 2, 3]


def test_published_rows_are_references_beside_user_rows_and_unranked(tmp_path, board):
    add_result(make_results(tmp_path / "r", 0.25), "Mine", board)
    [(key, b)] = boards(select(all_rows(board, published="main"), dataset="rc-night"))
    assert key == ("rc-night", "rnw-robotcar@1", "all")
    assert (b["source"] == "published").sum() == 10  # Table 1's RobotCar-Night rows
    assert b.loc[b["source"] == "published", "rank"].isna().all()
    assert list(b.loc[b["source"] == "user", "rank"]) == [1]
    # Sorted by AbsRel: 0.25 sits between PackNet (0.2836) and RNW (0.1205)
    methods = list(b["method"])
    assert methods.index("RNW") < methods.index("Mine") < methods.index("PackNet")
    text = render_text(b)
    assert "real RobotCar-Night (paper)" in text and "published" in text and "ref" in text
    assert "sha256:aaaaaaaaaaaa" in text


def test_user_rows_on_different_data_content_rank_separately(tmp_path, board):
    add_result(make_results(tmp_path / "x", 0.3, manifest="1" * 64), "X", board)
    add_result(make_results(tmp_path / "y", 0.2, manifest="2" * 64), "Y", board)
    add_result(make_results(tmp_path / "z", 0.1, manifest="1" * 64), "Z", board)
    b = rank(all_rows(board, published="none"))
    ranks = dict(zip(b["method"], b["rank"]))
    assert ranks == {"Z": 1, "X": 2, "Y": 1}


def test_boards_are_separate_per_protocol_and_one_ranking_across_them_is_refused(tmp_path, board):
    add_result(make_results(tmp_path / "p1", 0.2), "M40", board)
    add_result(make_results(tmp_path / "p2", 0.1, protocol=STEPS_PROTOCOL), "M60", board)
    df = all_rows(board, published="none")
    listed = boards(df)  # listing every board apart is fine
    assert [k for k, _ in listed] == [("rc-night", "rnw-robotcar@1", "all"), ("rc-night", "steps-robotcar@1", "all")]
    assert all(list(g["rank"]) == [1] for _, g in listed)
    with pytest.raises(NightbenchError) as exc:
        boards(df, single=True)
    msg = str(exc.value)
    assert "ranked only within one protocol" in msg and "not comparable" in msg
    assert "max_depth: 40.0 vs 60.0" in msg


def test_unversioned_protocol_name_selects_all_its_versions(tmp_path, board):
    add_result(make_results(tmp_path / "v1", 0.2), "M", board)
    assert len(select(all_rows(board, published="none"), protocol="rnw-robotcar")) == 1
    assert len(select(all_rows(board, published="none"), protocol="rnw-robotcar@2")) == 0


def test_duplicates_and_redefined_protocols_are_refused_and_board_untouched(tmp_path, board):
    res = make_results(tmp_path / "r", 0.2)
    add_result(res, "M", board)
    before = board.read_bytes()
    with pytest.raises(NightbenchError, match="already on the board as 'M'"):
        add_result(res, "Other", board)
    with pytest.raises(NightbenchError, match="already has a row"):
        add_result(make_results(tmp_path / "r2", 0.3), "M", board)
    changed = dict(RC_PROTOCOL, max_depth=50.0)
    with pytest.raises(NightbenchError, match="different definition"):
        add_result(make_results(tmp_path / "r3", 0.3, protocol=changed), "N", board)
    assert board.read_bytes() == before
    add_result(make_results(tmp_path / "r2", 0.3), "M", board, replace=True)
    df = load_board(board)
    assert len(df) == 1 and df.iloc[0]["abs_rel"] == pytest.approx(0.3)


@pytest.mark.parametrize("content, match", [
    (None, "does not exist"),
    ("{not json", "not valid JSON"),
    (json.dumps({"format": "something-else"}), "not a nightbench results file"),
    (json.dumps({"format": "nightbench-results", "format_version": 1, "protocol": {"name": "p@1"}, "split": "test",
                 "counts": {}, "dataset": {"name": "d", "manifest_hash": "h"}, "metrics": {"abs_rel": 0.1}}),
     "lacks metrics"),
    (json.dumps({"format": "nightbench-results", "format_version": 1, "protocol": {"name": "p@1"}, "split": "test",
                 "counts": {}, "dataset": {"name": "d"}, "metrics": {"abs_rel": 0.1}}), "no dataset.manifest_hash"),
])
def test_bad_results_files_are_one_line_errors(tmp_path, board, content, match):
    p = tmp_path / "results.json"
    if content is not None:
        p.write_text(content)
    with pytest.raises(NightbenchError, match=match) as exc:
        add_result(p, "M", board)
    assert "\n" not in str(exc.value) and str(p) in str(exc.value)
    assert not board.exists()


def test_nan_metric_and_empty_method_are_refused(tmp_path, board):
    res = make_results(tmp_path / "r", 0.2)
    data = json.loads(res.read_text())
    data["metrics"]["rmse"] = float("nan")
    res.write_text(json.dumps(data))
    with pytest.raises(NightbenchError, match="rmse"):
        add_result(res, "M", board)
    with pytest.raises(NightbenchError, match="--method"):
        add_result(make_results(tmp_path / "s", 0.2), "  ", board)


def test_exports_csv_md_html_round_trip(tmp_path, board):
    add_result(make_results(tmp_path / "a", 0.2), "Alpha", board)
    add_result(make_results(tmp_path / "b", 0.15), "Beta", board)
    df = select(all_rows(board, published="main"), dataset="rc-night")
    csv = pd.read_csv(StringIO(render(df, "csv")), dtype={"rank": "Int64"})
    assert len(csv) == 12 and set(csv["source"]) == {"user", "published"}
    user = csv[csv["source"] == "user"].set_index("method")
    assert user.loc["Beta", "rank"] == 1 and user.loc["Alpha", "rank"] == 2
    assert csv.loc[csv["method"] == "PackNet", "abs_rel"].item() == pytest.approx(0.2836)
    md = render(df, "md")
    table_lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len(table_lines) == 2 + 12 and all(ln.count("|") == table_lines[0].count("|") for ln in table_lines)
    assert "## rc-night / rnw-robotcar@1" in md

    class Rows(HTMLParser):
        def __init__(self):
            super().__init__()
            self.classes: list[str | None] = []

        def handle_starttag(self, tag, attrs):
            if tag == "tr":
                self.classes.append(dict(attrs).get("class"))

    parser = Rows()
    parser.feed(render(df, "html"))
    assert parser.classes.count("published") == 10 and len(parser.classes) == 13  # header + 12 rows


def test_cli_add_show_export_and_refusal(tmp_path, board):
    runner = CliRunner()
    r1, r2 = make_results(tmp_path / "a", 0.2), make_results(tmp_path / "b", 0.1, protocol=STEPS_PROTOCOL)
    res = runner.invoke(cli, ["leaderboard", "add", str(r1), "--method", "Alpha", "--board", str(board)])
    assert res.exit_code == 0, res.output
    assert "added 'Alpha'" in res.output
    res = runner.invoke(cli, ["leaderboard", "add", str(r2.parent), "--method", "Beta", "--board", str(board)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(cli, ["leaderboard", "show", "--board", str(board), "--dataset", "rc-night", "--ci"])
    assert res.exit_code == 0, res.output
    assert "rc-night / rnw-robotcar@1" in res.output and "rc-night / steps-robotcar@1" in res.output
    assert "0.2000 [0.1800, 0.2200]" in res.output
    res = runner.invoke(cli, ["leaderboard", "show", "--board", str(board), "--protocol", "rnw-robotcar@1",
                              "--protocol", "steps-robotcar@1"])
    assert res.exit_code == 2
    assert res.output.startswith("error: rows are ranked only within one protocol")
    assert "Traceback" not in res.output
    out = tmp_path / "board.html"
    res = runner.invoke(cli, ["leaderboard", "export", "--board", str(board), "--format", "html", "--out", str(out),
                              "--published", "none"])
    assert res.exit_code == 0, res.output
    page = out.read_text()
    assert page.startswith("<!DOCTYPE html>") and "Alpha" in page and "Beta" in page
    assert "<td>published</td>" not in page
    res = runner.invoke(cli, ["leaderboard", "add", str(tmp_path / "nope.json"), "--method", "X",
                              "--board", str(board)])
    assert res.exit_code == 2 and "does not exist" in res.output


def test_cli_subprocess_uses_board_from_environment(tmp_path, monkeypatch):
    res_path = make_results(tmp_path / "r", 0.2)
    env = dict(os.environ, NIGHTBENCH_BOARD=str(tmp_path / "env_board.csv"))
    cmd = [sys.executable, "-m", "nightbench.cli.main", "leaderboard"]
    p = subprocess.run(cmd + ["add", str(res_path), "--method", "Sub"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "env_board.csv").is_file()
    monkeypatch.setenv("NIGHTBENCH_BOARD", env["NIGHTBENCH_BOARD"])  # the rest in-process
    runner = CliRunner()
    res = runner.invoke(cli, ["leaderboard", "export", "--format", "md", "--published", "main", "--dataset",
                              "rc-night"])
    assert res.exit_code == 0, res.output
    assert "| 1 | Sub | user |" in res.stdout and "| ref | RNW | published | 0.1205 |" in res.stdout
    res = runner.invoke(cli, ["leaderboard", "show", "--dataset", "rc-night", "--dataset", "ns-night"])
    assert res.exit_code == 2 and res.stderr.startswith("error: ") and "one dataset" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_published_rows_are_complete_and_well_formed():
    pub = published_rows()
    assert set(pub["table"]) == {"Table 1", "Ablation", "Supp. reference scenes", "Supp. mixed data", "STEPS README"}
    steps = pub[pub["table"] == "STEPS README"]
    assert list(steps["protocol"]) == ["steps-robotcar@1", "steps-nuscenes@1", "steps-nuscenes@1"]
    assert steps["citation"].str.contains("ICRA 2023").all()
    pub = pub[pub["table"] != "STEPS README"]
    assert (pub["source"] == "published").all() and pub["citation"].str.contains("ICCV 2021").all()
    counts = pub.groupby(["table", "dataset"]).size().to_dict()
    assert counts == {("Table 1", "rc-night"): 10, ("Table 1", "ns-night"): 6, ("Ablation", "rc-night"): 7,
                      ("Ablation", "ns-night"): 7, ("Supp. reference scenes", "ns-night"): 7,
                      ("Supp. mixed data", "ns-night"): 5}
    protos = dict(zip(pub["dataset"], pub["protocol"]))
    assert protos == {"rc-night": "rnw-robotcar@1", "ns-night": "rnw-nuscenes@1"}
    assert ((pub[["a1", "a2", "a3"]] <= 1).all().all() and (pub["a1"] <= pub["a2"]).all()
            and (pub["a2"] <= pub["a3"]).all())


def test_rows_repeated_verbatim_across_paper_tables_are_shown_once_with_their_printed_decimals(tmp_path):
    pub = select(all_rows(tmp_path / "none.csv", published="all"), dataset="ns-night", protocol="rnw-nuscenes")
    # 6 (Table 1) + 7 (ablation) + 7 (supp. reference scenes) + 5 (supp. mixed) rows, of which Table 1's five
    # baselines reappear verbatim in the reference-scenes table and the ablation's MonoDepth2 in the mixed table
    assert len(pub) == 25 - 5 - 1
    fm = pub[(pub["method"] == "FM") & (pub["abs_rel"] == 1.1383)]
    assert list(fm["table"]) == ["Table 1 + Supp. reference scenes"]
    [(_, board_rows)] = boards(pub)
    shown = display_frame(board_rows).set_index("reference")
    assert shown.loc["Ablation as 'Full Method'", "AbsRel"] == "0.315"  # the ablation prints 3 decimals
    assert shown.loc["Table 1 as 'Our'", "SqRel"] == "3.7926"


def test_real_eval_output_goes_on_the_board_beside_the_papers_rows(tmp_path, board):
    from support.street_scene import scored_scene

    s = scored_scene(tmp_path / "scene")
    res = s["res"]
    row = add_result(s["results"], "analytic", board)
    assert row["protocol"] == "rnw-nuscenes@1" and row["dataset"] == "ns-night"
    assert row["manifest_hash"] == res["dataset"]["manifest_hash"]
    assert row["predictions_sha256"] == res["predictions"]["sha256"] and row["images"] == "5"
    assert row["abs_rel"] == pytest.approx(res["metrics"]["abs_rel"], rel=1e-12)
    assert load_board(board).iloc[0]["abs_rel"] == res["metrics"]["abs_rel"]  # stored at full precision
    assert json.loads(row["ci95"])["rmse"] == pytest.approx(res["ci95"]["rmse"])
    [(key, b)] = boards(select(all_rows(board, published="main"), dataset="ns-night"))
    assert key == ("ns-night", "rnw-nuscenes@1", "all")
    assert list(b.loc[b["source"] == "user", "method"]) == ["analytic"] and (b["source"] == "published").sum() == 6


def test_corrupt_board_files_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(NightbenchError, match="not a nightbench leaderboard"):
        load_board(bad)
    bad.write_text("dataset,protocol,method,abs_rel\nrc-night,rnw-robotcar@1,M,oops\n")
    with pytest.raises(NightbenchError, match="abs_rel holds a non-number"):
        load_board(bad)
    r = CliRunner().invoke(cli, ["leaderboard", "show", "--board", str(bad)])
    assert r.exit_code == 2 and r.output.startswith(f"error: {bad}: column abs_rel")
