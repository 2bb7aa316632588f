"""Every published number shipped in nightbench/data/published/*.yaml equals the paper's LaTeX source.

The tables are parsed from ../shared/reference/rnw_paper.tex here, independently of the YAML files
(commented-out LaTeX rows are not part of the paper and are ignored).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from nightbench.leaderboard.published import PUBLISHED_DIR, load_published_file
from nightbench.metrics.core import PAPER_METRICS

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
TEX = SHARED / "reference" / "rnw_paper.tex"
# Tables whose rows carry no dataset header: both supplementary tables are on nuScenes-Night (their captions).
DEFAULT_DATASET = {"tab.compare_scenes": "ns-night", "tab.mix": "ns-night"}
HEADERS = {"RobotCar-Night": "rc-night", "nuScenes-Night": "ns-night"}

pytestmark = pytest.mark.skipif(not TEX.is_file(), reason=f"paper source not available at {TEX} (../shared absent)")


def _strip_comments(tex: str) -> str:
    return "\n".join(re.sub(r"(?<!\\)%.*$", "", ln) for ln in tex.splitlines())


def _clean_label(cell: str) -> str:
    cell = re.sub(r"\\cite\{[^}]*\}", "", cell)
    cell = re.sub(r"\\(?:underline|textbf|emph)\{([^}]*)\}", r"\1", cell)
    cell = cell.replace("$", "")
    return " ".join(cell.split())


def _number(cell: str) -> float:
    m = re.fullmatch(r"\s*(?:\\(?:textbf|underline)\{)?\s*([0-9]+\.[0-9]+)\s*\}?\s*", cell)
    assert m, f"not a number cell: {cell!r}"
    return float(m.group(1))


def parse_tables(tex: str) -> dict[str, list[tuple[str, str, list[float]]]]:
    """label -> [(dataset, row label, 7 metrics)] for every tabular followed by a \\label{tab.*}."""
    tex = _strip_comments(tex)
    tables = {}
    for m in re.finditer(r"\\begin\{tabular\}\{[^}]*\}(.*?)\\end\{tabular\}(.*?)\\label\{(tab\.[^}]+)\}", tex, re.S):
        body, label = m.group(1), m.group(3)
        dataset = DEFAULT_DATASET.get(label)
        rows = []
        for raw in body.split(r"\\"):
            raw = raw.replace(r"\hline", "").strip()
            if not raw:
                continue
            header = re.search(r"\\multicolumn\{8\}\{c\}\{.*(RobotCar-Night|nuScenes-Night)\}", raw)
            if header:
                dataset = HEADERS[header.group(1)]
                continue
            cells = raw.split("&")
            if len(cells) != 8 or cells[0].strip() == "Method":
                continue
            rows.append((dataset, _clean_label(cells[0]), [_number(c) for c in cells[1:]]))
        tables[label] = rows
    return tables


@pytest.fixture(scope="module")
def paper_tables():
    return parse_tables(TEX.read_text())


def test_parser_finds_the_four_result_tables(paper_tables):
    assert set(paper_tables) == {"tab.compare", "tab.ablation", "tab.compare_scenes", "tab.mix"}
    assert [len(paper_tables[k]) for k in ("tab.compare", "tab.ablation", "tab.compare_scenes", "tab.mix")] == \
        [16, 14, 7, 5]
    # the commented-out (Mix) rows inside Table 1's source are not part of the paper
    assert not any("Mix" in lbl for _, lbl, _ in paper_tables["tab.compare"])


PAPER_FILES = [p for p in sorted(PUBLISHED_DIR.glob("*.yaml"))
               if load_published_file(p)[0]["source_document"] == "rnw_paper.tex"]


@pytest.mark.parametrize("yaml_file", PAPER_FILES, ids=lambda p: p.name)
def test_every_shipped_number_matches_the_paper(paper_tables, yaml_file):
    rows = load_published_file(yaml_file)
    labels = {r["table_label"] for r in rows}
    assert len(labels) == 1
    expected = paper_tables[labels.pop()]
    got = [(r["dataset"], r["label"], [r[m] for m in PAPER_METRICS]) for r in rows]
    assert len(got) == len(expected), "every row of the paper table is shipped, and nothing else"
    for g, e in zip(got, expected):
        assert g == e


def test_every_paper_table_is_shipped(paper_tables):
    shipped = {load_published_file(f)[0]["table_label"] for f in PAPER_FILES}
    assert shipped == set(paper_tables)


def test_steps_rows_match_the_readme_lines_they_quote():
    """STEPS's README prints each result as a PyTable line ``| 0.170 | 1.686 | ... |`` in the order abs_rel, sq_rel,
    rmse, rmse_log, a1, a2, a3; every shipped number equals its quoted line, under STEPS's own protocols."""
    import yaml

    doc = yaml.safe_load((PUBLISHED_DIR / "steps_readme.yaml").read_text())
    assert doc["source_document"].startswith("github ucaszyp/STEPS")
    rows = load_published_file(PUBLISHED_DIR / "steps_readme.yaml")
    assert [(r["dataset"], r["protocol"]) for r in rows] == [("rc-night", "steps-robotcar@1"),
                                                              ("ns-night", "steps-nuscenes@1"),
                                                              ("ns-night-denoised", "steps-nuscenes@1")]
    for raw, row in zip(doc["rows"], rows):
        quoted = [float(c) for c in raw["quote"].strip("|").split("|")]
        assert quoted == [row[m] for m in PAPER_METRICS]
