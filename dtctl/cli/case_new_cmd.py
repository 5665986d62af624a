"""``dtctl case new``: write a commented case template (registered on the ``case`` group)."""

from __future__ import annotations

import re

import click

from dtctl.templates import CASE_TEMPLATES


def _name(ctx, param, value):
    if value is not None and not re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", value):
        raise click.BadParameter(f"'{value}': a case name is lowercase letters, digits and '-' (e.g. my-plant)")
    return value


@click.command("new")
@click.option("--template", "kind", type=click.Choice(CASE_TEMPLATES), default="discrete", show_default=True,
              help="discrete map, continuous ODE, mechanical M qdd + F = G u, or input-output model.")
@click.option("--name", default=None, callback=_name, help="Case name (default: my-<template>).")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None, help="Write to this file (refused if it exists) instead of stdout.")
def case_new(kind, name, out):
    """A commented case file that analyzes and simulates as written."""
    from pathlib import Path

    from dtctl.templates import case_template

    text = case_template(kind, name)
    if out is None:
        click.echo(text, nl=False)
        return
    path = Path(out)
    if path.exists():
        click.echo(f"{out}: exists; not overwritten (choose another --out or remove it)", err=True)
        raise SystemExit(2)
    from dtctl.io import atomic_write_text

    atomic_write_text(path, text)
    click.echo(f"wrote {out} (template {kind}); next: dtctl analyze {out}", err=True)
