"""``dtctl cache info|clear``: the disk cache of the compiled (numba) kernels (dtctl.sim.jitcache)."""

from __future__ import annotations

import json

import click


@click.group()
def cache():
    """The disk cache of the compiled kernels: a second `simulate --engine numba` of a case loads them instead of compiling.

    The cache is $DTCTL_CACHE_DIR, else $XDG_CACHE_HOME/dtctl, else ~/.cache/dtctl;
    DTCTL_NO_DISK_CACHE=1 turns it off (the kernels are then compiled in memory).
    """


@cache.command()
@click.option("--json", "as_json", is_flag=True, help="Print the information as JSON.")
def info(as_json):
    """Where the cache is, how many kernels it holds, their size, the numba version."""
    from dtctl.cli.main import run_guarded

    def action():
        from dtctl.sim.jitcache import cache_info

        found = vars(cache_info())
        if as_json:
            click.echo(json.dumps(found, indent=2))
            return
        click.echo(f"path: {found['path']}")
        click.echo(f"kernels: {found['kernels']}")
        click.echo(f"files: {found['files']}")
        click.echo(f"size: {found['size_bytes']} bytes")
        click.echo(f"numba: {found['numba_version']}")
        click.echo(f"enabled: {'yes' if found['enabled'] else 'no (DTCTL_NO_DISK_CACHE is set)'}")

    run_guarded(action)


@cache.command()
def clear():
    """Remove every cached kernel (nothing to do when the cache is empty or absent)."""
    from dtctl.cli.main import run_guarded

    def action():
        from dtctl.sim.jitcache import cache_dir, clear_cache

        removed = clear_cache()
        click.echo(f"removed {removed} kernel{'s' if removed != 1 else ''} from {cache_dir()}")

    run_guarded(action)
