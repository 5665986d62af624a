"""``dtctl cache info|clear``: the disk caches of the compiled (numba) kernels (dtctl.sim.jitcache) and of ``dtctl analyze``'s output (dtctl.cli.analysis_cache)."""

from __future__ import annotations

import json

import click


@click.group()
def cache():
    """The disk caches: compiled kernels (a second `simulate --engine numba` loads them) and `analyze` outputs.

    The cache is $DTCTL_CACHE_DIR, else $XDG_CACHE_HOME/dtctl, else ~/.cache/dtctl;
    DTCTL_NO_DISK_CACHE=1 turns it off (the kernels are then compiled in memory, every
    `analyze` computes).
    """


@cache.command()
@click.option("--json", "as_json", is_flag=True, help="Print the information as JSON.")
def info(as_json):
    """Where the cache is, how many kernels and analysis outputs it holds, their size, the numba version."""
    from dtctl.cli.main import run_guarded

    def action():
        from dtctl.cli.analysis_cache import entries_info
        from dtctl.sim.jitcache import cache_info

        found = vars(cache_info())
        found["analysis"] = entries_info()
        if as_json:
            click.echo(json.dumps(found, indent=2))
            return
        click.echo(f"path: {found['path']}")
        click.echo(f"kernels: {found['kernels']}")
        click.echo(f"files: {found['files']}")
        click.echo(f"size: {found['size_bytes']} bytes")
        click.echo(f"numba: {found['numba_version']}")
        click.echo(f"enabled: {'yes' if found['enabled'] else 'no (DTCTL_NO_DISK_CACHE is set)'}")
        click.echo(f"analysis outputs: {found['analysis']['entries']} ({found['analysis']['size_bytes']} bytes, {found['analysis']['path']})")

    run_guarded(action)


@cache.command()
def clear():
    """Remove every cached kernel and analysis output (nothing to do when the cache is empty or absent)."""
    from dtctl.cli.main import run_guarded

    def action():
        from dtctl.cli import analysis_cache
        from dtctl.sim.jitcache import cache_dir, clear_cache

        removed = clear_cache()
        outputs = analysis_cache.clear()
        click.echo(f"removed {removed} kernel{'s' if removed != 1 else ''} and {outputs} analysis output{'s' if outputs != 1 else ''}"
                   f" from {cache_dir()}")

    run_guarded(action)
