"""docs/case-format.md documents every key the case schema accepts.

The pydantic models of dtctl.case.schema are walked from CaseSpec; each key is
named by its path (``.*.`` for a value of a mapping, ``[].`` for an item of a
list) and must appear in backticks in the page. A model reached twice (a
scenario's ``reference`` is a ``reference``) is documented once, at its first
path. A key added to the schema without documentation fails here.
"""

from __future__ import annotations

import typing
from pathlib import Path

from pydantic import BaseModel

from dtctl.case.schema import CaseSpec

DOC = Path(__file__).resolve().parents[1] / "docs" / "case-format.md"


def _models(annotation) -> list:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found = []
    for argument in typing.get_args(annotation):
        found += _models(argument)
    return found


def _container(annotation) -> str:
    """``.*.`` when the models sit in a mapping's values, ``[].`` in a list, ``.`` else."""
    origin = typing.get_origin(annotation)
    if origin is dict:
        return ".*."
    if origin is list:
        return "[]."
    arguments = typing.get_args(annotation)
    if any(isinstance(a, type) and issubclass(a, BaseModel) for a in arguments):
        return "."  # a model or a list of it (a MIMO case's reference per output): the model's own keys
    for argument in arguments:
        inner = typing.get_origin(argument)
        if inner is dict:
            return ".*."
        if inner is list:
            return "[]."
    return "."


def schema_paths() -> list[str]:
    """Every key path of the case schema, each model's keys listed once."""
    paths, seen = [], set()

    def walk(model, prefix):
        if model in seen:
            return
        seen.add(model)
        for name, field in model.model_fields.items():
            path = prefix + name
            paths.append(path)
            for sub in _models(field.annotation):
                walk(sub, path + _container(field.annotation))

    walk(CaseSpec, "")
    return paths


def test_the_walker_sees_nested_keys():
    paths = schema_paths()
    # a sanity check of the walker itself against keys known to exist
    assert {"name", "parameters.*.bounds", "reference.terms[].period", "scenarios.*.plant_case", "testbed.camera.noise_far"} <= set(paths)


def test_every_schema_key_is_documented():
    text = DOC.read_text()
    missing = [path for path in schema_paths() if f"`{path}`" not in text]
    assert not missing, f"docs/case-format.md does not document: {missing}"
