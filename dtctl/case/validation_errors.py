"""Turn pydantic validation errors into CaseIssues with YAML key paths."""

from __future__ import annotations

import types
import typing

from pydantic import BaseModel, ValidationError

from dtctl.errors import CaseIssue

_MEMBER_WORDS = {
    "str": "a string",
    "int": "an integer",
    "float": "a number",
    "bool": "true/false",
    "list": "a list",
    "dict": "a mapping",
    "tuple": "a list",
    "none": "nothing",
}


def issues_from_validation(error: ValidationError, root: type[BaseModel]) -> list[CaseIssue]:
    """Convert a pydantic ``ValidationError`` into case issues.

    Parameters
    ----------
    error : pydantic.ValidationError
        The error raised while validating ``root``.
    root : type of BaseModel
        The model that was validated (used to list the keys a mapping accepts).

    Returns
    -------
    list of CaseIssue
        One issue per key path; the alternatives of a union are merged.
    """
    grouped: dict[str, list[tuple[dict, list, list]]] = {}
    for entry in error.errors(include_url=False):
        path_parts, member_tags = _split_location(entry["loc"], root)
        grouped.setdefault(format_path(path_parts), []).append((entry, member_tags, path_parts))
    return [CaseIssue(key, _message(entries, root)) for key, entries in grouped.items()]


def format_path(parts) -> str:
    """Render a key path: ``("parameters", "theta1", "bounds", 1)`` -> ``parameters.theta1.bounds[1]``."""
    text = ""
    for part in parts:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += f".{part}" if text else str(part)
    return text


def _message(entries, root) -> str:
    first, _, parts = entries[0]
    if first["type"] == "extra_forbidden":
        allowed = _allowed_keys(parts[:-1], root)
        hint = f"; expected one of: {', '.join(allowed)}" if allowed else ""
        return f"unknown key '{parts[-1]}'{hint}"
    if first["type"] == "missing":
        return "required key is missing"
    if entries[0][1] == ["key"]:
        return f"invalid name '{parts[-1]}': {_lower_first(first['msg'])}"
    if len(entries) > 1 or entries[0][1]:
        tags = []
        for _, member_tags, _ in entries:
            if member_tags:
                tags.append(_member_word(member_tags[0]))
        expected = " or ".join(dict.fromkeys(tags)) or "a valid value"
        return f"expected {expected}, found {_describe_input(first.get('input'))}"
    message = first["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    return f"{message} (found {_describe_input(first.get('input'))})" if first["type"] != "value_error" else message


def _lower_first(text: str) -> str:
    """Lower-case the first letter only: a regex in the message keeps its case (``[A-Za-z]``)."""
    return text[:1].lower() + text[1:]


def _member_word(tag: str) -> str:
    base = tag.split("[", 1)[0].lower()
    if base in ("constrained-str",):
        return "a name (a letter, then letters, digits or _)"
    return _MEMBER_WORDS.get(base, tag)


def _describe_input(value) -> str:
    if isinstance(value, bool):
        return f"boolean {value}"
    if isinstance(value, (dict, list)):
        return "a mapping" if isinstance(value, dict) else "a list"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _split_location(loc, root):
    """Split a pydantic location into the YAML key path and union-member tags."""
    annotation: object = root
    parts: list = []
    for index, part in enumerate(loc):
        if part == "[key]":  # pydantic's marker for an invalid mapping key
            return parts, ["key"]
        step = _descend(annotation, part)
        if step is _NOT_A_KEY:
            return parts, list(loc[index:])
        parts.append(part)
        annotation = step
    return parts, []


_NOT_A_KEY = object()


def _descend(annotation, part):
    """The annotation reached from ``annotation`` through key ``part``."""
    for candidate in _alternatives(annotation):
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            if isinstance(part, str) and part in candidate.model_fields:
                return candidate.model_fields[part].annotation
            if isinstance(part, str):
                # an unknown key of this model (extra_forbidden)
                return None
        origin = typing.get_origin(candidate)
        if origin is dict and isinstance(part, str):
            args = typing.get_args(candidate)
            return args[1] if args else None
        if origin in (list, tuple) and isinstance(part, int):
            args = typing.get_args(candidate)
            return args[0] if args else None
    return _NOT_A_KEY


def _alternatives(annotation):
    """The members of a Union/Optional/Annotated annotation (or itself)."""
    if annotation is None:
        return []
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _alternatives(typing.get_args(annotation)[0])
    if origin is typing.Union or origin is types.UnionType:
        members = []
        for arg in typing.get_args(annotation):
            members.extend(_alternatives(arg))
        return members
    return [annotation]


def _allowed_keys(parts, root) -> list[str]:
    annotation: object = root
    for part in parts:
        annotation = _descend(annotation, part)
        if annotation is _NOT_A_KEY or annotation is None:
            return []
    for candidate in _alternatives(annotation):
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            return list(candidate.model_fields)
    return []
