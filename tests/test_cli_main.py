"""The CLI group: help lists every command, version, and user errors become one line with exit code 2."""

import subprocess
import sys

from click.testing import CliRunner
from nightbench.cli.main import COMMANDS, cli

from nightbench import __version__


def test_help_lists_every_command():
    result = CliRunner().invoke(cli, ["--help"])
    assert result.exit_code == 0
    for name in COMMANDS:
        assert name in result.output


def test_version_subprocess():
    out = subprocess.run([sys.executable, "-m", "nightbench.cli.main",
                          "--version"], capture_output=True, text=True, check=True)
    assert __version__ in out.stdout


def test_every_command_is_importable():
    runner = CliRunner()
    for name in COMMANDS:
        result = runner.invoke(cli, [name, "--help"])
        assert result.exit_code == 0, f"{name}: {result.output}"


def test_file_system_refusal_is_one_line(tmp_path):
    """An OSError (here: writing under a regular file) becomes `error: <path>: <reason>`, exit 2, no traceback."""
    from click.testing import CliRunner
    from support.eval_data import make_nightbench

    make_nightbench(tmp_path / "ds", n=2)
    (tmp_path / "afile").write_text("x")
    r = CliRunner().invoke(cli, ["manifest", str(tmp_path / "ds"), "--out", str(tmp_path / "afile" / "m.json"),
                                 "--quiet"])
    assert r.exit_code == 2 and "Traceback" not in r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {tmp_path / 'afile'}"), lines
    assert (tmp_path / "afile").read_text() == "x"
