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
    """Where the cache is, how many kernels, analysis outputs, C stack measurements and C loops it holds, their size, the numba version."""
    from dtctl.cli.main import run_guarded

    def action():
        from dtctl.cli.analysis_cache import entries_info
        from dtctl.codegen import cloop, stack_cache
        from dtctl.sim.jitcache import cache_info

        found = vars(cache_info())
        found["analysis"] = entries_info()
        found["c_stack"] = stack_cache.entries_info()
        found["c_loops"] = cloop.entries_info()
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
        click.echo(f"C stack measurements: {found['c_stack']['entries']} ({found['c_stack']['size_bytes']} bytes, {found['c_stack']['path']})")
        click.echo(f"C loops: {found['c_loops']['entries']} ({found['c_loops']['size_bytes']} bytes, {found['c_loops']['path']})")

    run_guarded(action)


@cache.command()
def clear():
    """Remove every cached kernel, analysis output, C stack measurement and C loop (nothing to do when the cache is empty or absent)."""
    from dtctl.cli.main import run_guarded

    def action():
        from dtctl.cli import analysis_cache
        from dtctl.codegen import cloop, stack_cache
        from dtctl.sim.jitcache import cache_dir, clear_cache

        removed = clear_cache()
        outputs = analysis_cache.clear()
        stacks = stack_cache.clear()
        loops = cloop.clear()
        click.echo(f"removed {removed} kernel{'s' if removed != 1 else ''}, {outputs} analysis output{'s' if outputs != 1 else ''},"
                   f" {stacks} C stack measurement{'s' if stacks != 1 else ''} and {loops} C loop{'s' if loops != 1 else ''} from {cache_dir()}")

    run_guarded(action)
