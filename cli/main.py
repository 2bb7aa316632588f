"""The ``nightbench`` command group. Subcommands load lazily so ``--help`` stays fast."""

from __future__ import annotations

import importlib
import sys

import click

from nightbench import __version__
from nightbench.errors import NightbenchError

# name -> (module:attribute, one-line help). Each module holds one click command or group.
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("nightbench.cli.synth:synth", "Render the synthetic world into raw RobotCar / nuScenes logs."),
    "build": ("nightbench.cli.build:build", "Build RC-Night/RC-Day or NS-Night/NS-Day datasets from raw logs."),
    "splits": ("nightbench.cli.splits:splits", "Import and convert published split files."),
    "eval": ("nightbench.cli.eval:eval_cmd", "Score depth predictions under a named protocol."),
    "pack": ("nightbench.cli.pack:pack", "Write a dataset's sparse GT pack, which eval reads instead of every GT map."),
    "compare": ("nightbench.cli.compare:compare", "Paired bootstrap test between two results.json files."),
    "verify": ("nightbench.cli.verify:verify", "Check a dataset's files against its build or a shared manifest."),
    "manifest": ("nightbench.cli.manifest:manifest", "Write a shareable manifest (paths, sizes, SHA-256; no data)."),
    "leaderboard": ("nightbench.cli.leaderboard:leaderboard", "Add, show and export leaderboard rows."),
    "protocols": ("nightbench.cli.protocols:protocols", "List and show the evaluation protocols."),
    "train": ("nightbench.cli.train:train", "Train the bundled RNW baseline (day model, then RNW)."),
    "predict": ("nightbench.cli.predict:predict", "Write depth predictions for a dataset split."),
    "report": ("nightbench.cli.report:report", "Write a self-contained HTML report for a result."),
    "show": ("nightbench.cli.show:show", "Draw ground truth over images, export point clouds."),
    "demo": ("nightbench.cli.demo:demo", "Run everything end to end on the synthetic world."),
}


class UserError(click.ClickException):
    """A :class:`NightbenchError` as click shows it: ``error: <file>: <problem>`` and exit code 2."""

    exit_code = 2

    def show(self, file=None) -> None:
        click.echo(f"error: {self.format_message()}", err=True)


class LazyGroup(click.Group):
    """A click group whose subcommands are imported only when invoked."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        target, _ = COMMANDS[name]
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("nightbench.cli."):
                return None
            raise
        return getattr(module, attr)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except NightbenchError as exc:
            raise UserError(str(exc)) from None
        except BrokenPipeError:
            raise
        except OSError as exc:  # a file-system refusal (read-only, missing folder, disk full): one line, no traceback
            where = f"{exc.filename}: " if exc.filename else ""
            raise UserError(f"{where}{exc.strerror or exc}") from None

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(name, help_) for name, (_, help_) in COMMANDS.items()])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="nightbench")
def cli() -> None:
    """nightbench: reproducible nighttime monocular depth benchmarks."""


def main(argv: list[str] | None = None) -> None:
    """Console entry point: user errors become one line on stderr and exit code 2, never a traceback."""
    try:
        rv = cli.main(args=argv, prog_name="nightbench", standalone_mode=False)
    except NightbenchError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(1)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":
    main()
