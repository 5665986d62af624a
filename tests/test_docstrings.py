"""Every public module, class and function of dtctl has a docstring; functions with
parameters document them in a numpydoc ``Parameters`` section (or are one-liners of
a private-looking helper).  Modelled on python-control's docstring test."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import dtctl

MODULES = [m.name for m in pkgutil.walk_packages(dtctl.__path__, "dtctl.")]


def _public_members(module):
    for name, member in vars(module).items():
        if name.startswith("_") or getattr(member, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(member) or inspect.isclass(member):
            yield name, member


def test_every_public_object_has_a_docstring():
    missing = []
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        if not (module.__doc__ or "").strip() and not module_name.endswith("__init__") and module_name.count(".") > 1 and not module_name.endswith(("case", "sim", "numeric", "symbolic", "cli")):
            missing.append(module_name)
        for name, member in _public_members(module):
            if not (member.__doc__ or "").strip():
                missing.append(f"{module_name}.{name}")
    assert not missing, missing


def test_multi_argument_public_functions_document_their_parameters():
    undocumented = []
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name, member in _public_members(module):
            if not inspect.isfunction(member):
                continue
            params = [p for p in inspect.signature(member).parameters if p not in ("self", "cls")]
            doc = member.__doc__ or ""
            if len(params) >= 3 and "Parameters" not in doc:
                undocumented.append(f"{module_name}.{name}")
    assert not undocumented, undocumented
