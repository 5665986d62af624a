"""Package data: commented case templates (``dtctl case new``) and the jinja templates of
the HTML pages (reports, their index, sweep pages), with the one jinja environment that
renders them.
"""

from __future__ import annotations

from functools import lru_cache

CASE_TEMPLATES = ("discrete", "continuous", "mechanics", "io")
"""The templates of ``dtctl case new --template``."""


def case_template(kind: str, name: str | None = None) -> str:
    """The text of a commented case template.

    Parameters
    ----------
    kind : {"discrete", "continuous", "mechanics", "io"}
    name : str, optional
        Replaces the template's case name.

    Returns
    -------
    str
        A YAML case file that analyzes and simulates as written.
    """
    from importlib import resources  # here: every dtctl command imports this module (the CLI's choices)

    if kind not in CASE_TEMPLATES:
        raise ValueError(f"template '{kind}': expected one of {', '.join(CASE_TEMPLATES)}")
    text = resources.files(__name__).joinpath("cases", f"{kind}.yaml").read_text(encoding="utf-8")
    if name is not None:
        lines = text.splitlines(keepends=True)
        for i, line in enumerate(lines):
            if line.startswith("name:"):
                comment = line.partition("#")[2]
                lines[i] = f"name: {name}" + (f"{' ' * max(1, 34 - len('name: ' + name))}#{comment}" if comment else "\n")
                break
        text = "".join(lines)
    return text


@lru_cache(maxsize=1)
def environment():
    """The jinja environment of every HTML page dtctl writes (autoescaping on).

    Returns
    -------
    jinja2.Environment
        Loads ``dtctl/templates/html/*.j2``; filters ``num`` (a number rounded
        to its meaning, :func:`dtctl.report.numbers.format_number`).
    """
    import jinja2

    from dtctl.report.numbers import format_number

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("dtctl.templates", "html"),
        autoescape=jinja2.select_autoescape(["html", "j2"], default=True),
    )
    env.filters["num"] = format_number
    return env
