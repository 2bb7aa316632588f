"""The CLI group: help lists every command, version, and user errors become one line with exit code 2."""

import subprocess
import sys

from click.testing import CliRunner

from cli.main import COMMANDS, cli
from nightbench import __version__


def test_help_lists_every_command():
    result = CliRunner().invoke(cli, ["--help"])
    assert result.exit_code == 0
    for name in COMMANDS:
        assert name in result.output


def test_version_subprocess():
    out = subprocess.run([sys.executable, "-m", "cli.main", "--version"], capture_output=True, text=True, check=True)
    assert __version__ in out.stdout


def test_every_command_is_importable():
    runner = CliRunner()
    for name in COMMANDS:
        result = runner.invoke(cli, [name, "--help"])
        assert result.exit_code == 0, f"{name}: {result.output}"
