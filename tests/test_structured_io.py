"""One-line errors for the text, JSON and YAML files users hand in (nightbench.io.structured), and the two inputs
that used to end in a traceback: a dataset.json and a recipe that are not UTF-8."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli

from nightbench.errors import NightbenchError
from nightbench.io.structured import read_json, read_text, read_yaml


def test_missing_undecodable_and_malformed_files(tmp_path):
    f = tmp_path / "thing.json"
    with pytest.raises(NightbenchError, match="thing.json: results file does not exist"):
        read_json(f, "results file")
    f.write_bytes(b"{\"a\": 1}\n\xff\xfe")
    with pytest.raises(NightbenchError, match=r"results file is not UTF-8 text \(byte 9\)"):
        read_json(f, "results file")
    f.write_text('{"a": 1,\n "b": }\n')
    with pytest.raises(NightbenchError, match=r"is not valid JSON \(Expecting value at line 2\)"):
        read_json(f)
    y = tmp_path / "r.yaml"
    y.write_text("a: 1\nb: [unclosed\n")
    with pytest.raises(NightbenchError, match=r"recipe file is not valid YAML \(.+ at line 3\)") as e:
        read_yaml(y, "recipe file")
    assert "\n" not in str(e.value)
    y.write_text("a: 1\nb: [2, 3]\n")
    assert read_yaml(y) == {"a": 1, "b": [2, 3]} and read_text(y) == "a: 1\nb: [2, 3]\n"


def test_binary_dataset_description_and_recipe_are_one_line_cli_errors(tmp_path):
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "dataset.json").write_bytes(b"\xff\xfe\x00garbage")
    res = CliRunner().invoke(cli, ["eval", "--dataset", str(ds), "--pred", str(ds), "--protocol", "rnw-robotcar"])
    assert res.exit_code == 2, res.output
    assert res.output == f"error: {ds / 'dataset.json'}: dataset description is not UTF-8 text (byte 0)\n"
    recipe = tmp_path / "recipe.yaml"
    recipe.write_bytes(b"\xff\xfe")
    res = CliRunner().invoke(cli, ["train", "day", "--dataset", str(ds), "--out", str(tmp_path / "run"),
                                   "--recipe", str(recipe), "--no-progress"])
    assert res.exit_code == 2
    assert res.output == f"error: {recipe}: recipe file is not UTF-8 text (byte 0)\n"
    assert not (tmp_path / "run").exists()
