"""Reading case files: size limit, strict YAML (no duplicate keys, no aliases)."""

from __future__ import annotations

from pathlib import Path

import yaml

from dtctl.errors import CaseError

MAX_FILE_BYTES = 1_000_000
"""Largest accepted case file (1 MB); real cases are a few kilobytes."""


class _StrictLoader(yaml.SafeLoader):
    """A SafeLoader that rejects duplicate mapping keys and aliases.

    PyYAML keeps the last of two equal keys silently; a case file must never
    lose a key unnoticed.  Aliases are refused because an alias bomb expands
    to an exponential amount of data for the validator.
    """

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.constructor.ConstructorError(
                None, None, "YAML aliases (*name) are not supported in case files", event.start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    f"duplicate key {key!r} (first given on line {seen[key] + 1})",
                    key_node.start_mark,
                )
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def read_case_document(path: str | Path) -> tuple[dict, bytes]:
    """Read and parse a case file into a plain mapping.

    Parameters
    ----------
    path : str or Path
        The case file.

    Returns
    -------
    document : dict
        The parsed top-level mapping.
    raw : bytes
        The file's bytes (hashed into reports).

    Raises
    ------
    CaseError
        For a missing, oversized, non-UTF-8, malformed, empty or non-mapping file.
    """
    file = str(path)
    path = Path(path)
    try:
        if not path.is_file():
            raise CaseError.single(file, "", "no such file (expected a YAML case file)")
        size = path.stat().st_size
    except OSError as exc:  # an unreadable folder, a name too long
        raise CaseError.single(file, "", f"cannot read the file: {exc.strerror or type(exc).__name__}") from None
    if size > MAX_FILE_BYTES:
        raise CaseError.single(
            file, "", f"file is {size / 1e6:.1f} MB; case files are limited to {MAX_FILE_BYTES / 1e6:.0f} MB"
        )
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CaseError.single(file, "", f"cannot read the file: {exc.strerror or type(exc).__name__}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CaseError.single(file, "", f"not UTF-8 text (byte {exc.start}); expected a YAML case file") from None
    try:
        document = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise CaseError.single(file, "", f"malformed YAML: {_describe_yaml_error(exc)}") from None
    except RecursionError:
        raise CaseError.single(file, "", "malformed YAML: nested too deeply") from None
    if document is None:
        raise CaseError.single(file, "", "file is empty; expected a mapping with keys name, kind, states, ...")
    if not isinstance(document, dict):
        raise CaseError.single(
            file, "", f"expected a mapping (key: value) at the top level, found {type(document).__name__}"
        )
    return document, raw


def _describe_yaml_error(exc: yaml.YAMLError) -> str:
    """One line: the problem and where it is (line and column, 1-based)."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    if mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return problem


StrictLoader = _StrictLoader
"""The strict YAML loader (no duplicate keys, no aliases), shared with sweep files."""

describe_yaml_error = _describe_yaml_error
"""One-line description of a YAML error (shared with sweep files)."""
