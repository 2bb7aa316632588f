"""``nightbench protocols list|show``: the shipped evaluation protocols."""

from __future__ import annotations

import click


@click.group("protocols")
def protocols() -> None:
    """List and show the evaluation protocols (splits/protocols/*.yaml)."""


@protocols.command("list")
def list_cmd() -> None:
    """One line per protocol: versioned name and description."""
    from nightbench.protocols import available_protocols

    for pid, proto in available_protocols().items():
        superseded = f"[superseded by {proto.superseded_by}] " if proto.superseded_by else ""
        click.echo(f"{pid:<28} {superseded}{proto.description}")


@protocols.command("show")
@click.argument("name")
def show_cmd(name: str) -> None:
    """Print the full definition of a protocol (name, name@version or a .yaml path) as YAML."""
    import yaml

    from nightbench.protocols import load_protocol

    proto = load_protocol(name)
    click.echo(yaml.safe_dump(proto.definition(), sort_keys=False, width=110).rstrip())
    if proto.not_comparable_with:
        click.echo(f"\nnote: results under {proto.id} are not comparable with {', '.join(proto.not_comparable_with)}.")
    if proto.superseded_by:
        click.echo(f"note: {proto.id} is superseded by {proto.superseded_by}; it stays so that results scored under it "
                   "can be read, but it is not the setup its name refers to.")
