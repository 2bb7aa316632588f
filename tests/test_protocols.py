"""Shipped protocols: their pinned definitions, lookup by name with or without version, user files, validation,
and the `nightbench protocols` command."""

import pytest
import yaml
from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.errors import NightbenchError
from nightbench.protocols import available_protocols, default_depth_bins, load_protocol, protocol_dir

MD4ALL = ("md4all-robotcar", "md4all-robotcar-metric", "md4all-nuscenes", "md4all-nuscenes-metric")
SHIPPED = {"rnw-robotcar@1", "rnw-nuscenes@1", "steps-robotcar@1", "steps-nuscenes@1", "adds-robotcar@1",
           *(f"{n}@{v}" for n in MD4ALL for v in (1, 2)),
           *(f"{n}-affine@1" for n in ("rnw-robotcar", "rnw-nuscenes", "md4all-robotcar", "md4all-nuscenes"))}


@pytest.mark.parametrize("name", ["rnw-robotcar", "rnw-nuscenes", "md4all-robotcar", "md4all-nuscenes"])
def test_zero_shot_variants_are_the_median_protocol_with_an_affine_disparity_fit(name):
    zero, median = load_protocol(f"{name}-affine"), load_protocol(name)
    assert zero.scaling == "affine_disparity" and median.id in zero.not_comparable_with
    diff = {k for k, v in zero.scoring_rules().items() if median.scoring_rules()[k] != v}
    expected = {"name", "base_name", "scaling"}
    expected |= {"version"} if median.version != 1 else set()  # md4all's are @2, the zero-shot variants @1
    expected |= {"median"} if median.median != "mean_of_middle" else set()  # the fit uses no median
    assert diff == expected


def test_all_shipped_protocols_load():
    assert set(available_protocols()) == SHIPPED


def test_rnw_robotcar_definition():
    p = load_protocol("rnw-robotcar@1")
    assert p.gt_crop["width"] == 1152 and p.gt_crop["height"] == 640 and p.crop_box(1280, 960) == (64, 160, 1152, 640)
    assert (p.resize_method, p.resize_domain) == ("nearest", "depth")
    assert (p.min_depth, p.max_depth, p.scaling, p.clip_after_scaling) == (1e-5, 40.0, "median", True)
    assert p.aggregation == "per_image_mean" and p.dataset_kind == "robotcar"
    assert p.depth_bins == (0, 10, 20, 40)


def test_rnw_nuscenes_definition():
    p = load_protocol("rnw-nuscenes")
    assert p.gt_crop is None and (p.resize_method, p.min_depth, p.max_depth) == ("nearest", 1e-5, 60.0)
    assert p.scaling == "median" and p.clip_after_scaling and p.dataset_kind == "nuscenes"


def test_steps_is_rnw_robotcar_at_60m_and_says_it_is_not_comparable():
    s, r = load_protocol("steps-robotcar"), load_protocol("rnw-robotcar")
    assert s.max_depth == 60.0
    diff = {k for k in s.definition() if s.definition()[k] != r.definition()[k]}
    assert diff <= {"name", "base_name", "description", "max_depth", "clip", "depth_bins", "citation", "notes",
                    "not_comparable_with"}
    assert "rnw-robotcar@1" in s.not_comparable_with and "steps-robotcar@1" in r.not_comparable_with
    out = CliRunner().invoke(cli, ["protocols", "show", "steps-robotcar"]).output
    assert "not comparable with rnw-robotcar@1" in out


@pytest.mark.parametrize("name,max_depth,scaling", [("md4all-robotcar", 50.0, "median"),
                                                     ("md4all-robotcar-metric", 50.0, "none"),
                                                     ("md4all-nuscenes", 80.0, "median"),
                                                     ("md4all-nuscenes-metric", 80.0, "none")])
def test_md4all_variants(name, max_depth, scaling):
    p = load_protocol(name)  # a bare name is the highest version: md4all's released evaluation
    assert p.version == 2 and not p.superseded_by
    assert (p.min_depth, p.max_depth, p.scaling, p.resize_method) == (0.1, max_depth, scaling,
                                                                       "bilinear_align_corners")
    assert (p.median, p.arithmetic, p.condition_groups[0]) == ("lower", "float32", "all")
    assert p.gt_crop == ({"mode": "box", "x": 0, "y": 0, "width": 1280, "height": 768, "expect_width": 1280,
                          "expect_height": 960} if "robotcar" in name else None)
    old = load_protocol(f"{name}@1")  # nightbench 0.1's: stays resolvable, says it is not md4all's setup
    assert old.superseded_by == f"{name}@2" and old.resize_method == "bilinear"
    out = CliRunner().invoke(cli, ["protocols", "list"]).output
    assert f"{name}@1" in out and f"[superseded by {name}@2]" in out
    shown = CliRunner().invoke(cli, ["protocols", "show", f"{name}@1"]).output
    assert f"note: {name}@1 is superseded by {name}@2" in shown


def test_lookup_with_and_without_version_and_unknown(tmp_path):
    assert load_protocol("rnw-robotcar").id == load_protocol("rnw-robotcar@1").id == "rnw-robotcar@1"
    # a newer version in the directory wins for a bare name; @1 still finds the old one
    d = tmp_path / "protos"
    d.mkdir()
    src = yaml.safe_load((protocol_dir() / "rnw-robotcar.yaml").read_text())
    (d / "a.yaml").write_text(yaml.safe_dump(src))
    (d / "b.yaml").write_text(yaml.safe_dump({**src, "version": 2, "max_depth": 30.0}))
    assert load_protocol("rnw-robotcar", d).version == 2
    assert load_protocol("rnw-robotcar@1", d).max_depth == 40.0
    with pytest.raises(NightbenchError, match=r"unknown protocol 'rnw-robotcar@3' \(available: rnw-robotcar@1, rnw"):
        load_protocol("rnw-robotcar@3", d)
    with pytest.raises(NightbenchError, match="unknown protocol 'kitti'"):
        load_protocol("kitti")
    (d / "c.yaml").write_text(yaml.safe_dump(src))
    with pytest.raises(NightbenchError, match="rnw-robotcar@1 is defined twice"):
        available_protocols(d)
    # the files are parsed once per listing: a file rewritten in place (same size) is read again
    (d / "c.yaml").unlink()
    (d / "b.yaml").write_text(yaml.safe_dump({**src, "version": 2, "max_depth": 20.0}))
    assert load_protocol("rnw-robotcar@2", d).max_depth == 20.0


def test_user_protocol_file_and_validation(tmp_path):
    src = yaml.safe_load((protocol_dir() / "rnw-nuscenes.yaml").read_text())
    good = tmp_path / "mine.yaml"
    good.write_text(yaml.safe_dump({**src, "name": "mine", "max_depth": 25.0}))
    p = load_protocol(str(good))
    assert p.id == "mine@1" and p.depth_bins == (0, 10, 20, 25)
    bad_cases = {
        "unknown field": ({**src, "extra": 1}, r"unknown field\(s\) extra"),
        "missing": ({k: v for k, v in src.items() if k != "scaling"}, r"missing field\(s\) scaling"),
        "bad scaling": ({**src, "scaling": "mean"}, r"'scaling' must be one of median, none"),
        "bad caps": ({**src, "min_depth": 50.0, "max_depth": 40.0}, r"min_depth < max_depth"),
        "bad resize": ({**src, "resize": {"method": "cubic", "domain": "depth"}}, r"resize.method must be"),
        "bad domain": ({**src, "resize": {"method": "nearest", "domain": "log"}}, r"resize.domain must be"),
        "name with @": ({**src, "name": "x@2"}, r"without '@'"),
        "bad version": ({**src, "version": "1"}, r"'version' must be an integer"),
        "bad crop": ({**src, "gt_crop": {"mode": "centre", "width": -3, "height": 4}}, r"gt_crop.width"),
        "bad bins": ({**src, "depth_bins": [0, 20, 10]}, r"'depth_bins' must be an increasing list"),
        "not a mapping": ([1, 2], r"must hold a YAML mapping"),
    }
    for label, (data, pattern) in bad_cases.items():
        f = tmp_path / f"{label.replace(' ', '_')}.yaml"
        f.write_text(yaml.safe_dump(data))
        with pytest.raises(NightbenchError, match=pattern):
            load_protocol(f)
    (tmp_path / "broken.yaml").write_text("name: [unclosed\n")
    with pytest.raises(NightbenchError, match="not valid YAML"):
        load_protocol(tmp_path / "broken.yaml")
    with pytest.raises(NightbenchError, match="protocol file does not exist"):
        load_protocol(tmp_path / "none.yaml")


def test_default_depth_bins():
    assert default_depth_bins(1e-5, 40) == [0, 10, 20, 40]
    assert default_depth_bins(1e-5, 60) == [0, 10, 20, 40, 60]
    assert default_depth_bins(0.1, 80) == [0, 10, 20, 40, 80]
    assert default_depth_bins(0.1, 50) == [0, 10, 20, 40, 50]
    assert default_depth_bins(0.1, 8) == [0, 8]


def test_protocols_cli_list_and_show():
    r = CliRunner().invoke(cli, ["protocols", "list"])
    assert r.exit_code == 0 and all(name in r.output for name in SHIPPED)
    r = CliRunner().invoke(cli, ["protocols", "show", "rnw-robotcar@1"])
    shown = yaml.safe_load(r.output.split("\nnote:")[0])
    assert shown == load_protocol("rnw-robotcar").definition()
    r = CliRunner().invoke(cli, ["protocols", "show", "nope"])
    assert r.exit_code == 2 and "error:" in r.stderr and "unknown protocol 'nope'" in r.stderr
