"""``dtctl case arm``: write the case file of a planar multi-link arm (issue 17; dtctl/models/arm.py)."""

from __future__ import annotations

import click


@click.command("arm")
@click.option("--links", type=click.IntRange(1, 3), default=2, show_default=True, help="Number of links.")
@click.option("--flexible", type=click.IntRange(0, 3), default=0, show_default=True, help="How many links, counted from the tip, are flexible.")
@click.option("--modes", type=click.IntRange(1, 3), default=1, show_default=True, help="Assumed clamped-free modes per flexible link.")
@click.option("--payload", type=click.FloatRange(0.0, 2.0), default=0.3, show_default=True, help="Payload mass M_L [kg] (the unknown parameter).")
@click.option("--period", type=click.FloatRange(min=0.0, min_open=True), default=0.01, show_default=True, help="Default sampling period T [s].")
@click.option("--beta", type=float, default=-0.5, show_default=True, help="Default output re-definition y_i = q_i + beta_i e_i_1 of each flexible link.")
@click.option("--name", default=None, help="Case name (default arm<links>-rigid or arm<links>-flexible).")
def case_arm(links, flexible, modes, payload, period, beta, name):
    """A planar arm derived with sympy.physics.mechanics; joint torques as inputs (docs/mimo.md)."""

    from dtctl.cli.main import run_guarded

    if flexible > links:
        raise click.UsageError(f"--flexible {flexible}: at most --links {links} links can be flexible")

    def action():
        from dtctl.models.arm import arm_case_yaml

        text = arm_case_yaml(links=links, flexible=flexible, modes=modes, payload=payload, period=period, beta=beta, name=name)
        click.echo(text, nl=False)

    run_guarded(action)
