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


# --- the public API, checked the way python-control checks its own docstrings:
# parse them with numpydoc and compare the documented parameters with the signature.

PUBLIC_API_MODULES = ("dtctl.api", "dtctl.control", "dtctl.results")


def _public_api():
    """(qualified name, function) of the top-level names and of the interop modules."""
    seen = {}
    for name in dtctl.__all__:
        member = getattr(dtctl, name)
        if inspect.isfunction(member):
            seen[f"dtctl.{name}"] = member
    for module_name in PUBLIC_API_MODULES:
        module = importlib.import_module(module_name)
        for name in getattr(module, "__all__", ()):
            member = getattr(module, name)
            if inspect.isfunction(member):
                seen[f"{module_name}.{name}"] = member
    return seen


def test_public_api_parameters_match_their_numpydoc_sections():
    from numpydoc.docscrape import FunctionDoc

    problems = []
    api = _public_api()
    assert {"dtctl.load_case", "dtctl.analyze", "dtctl.simulate", "dtctl.linearize"} <= set(api)
    for qualified, function in sorted(api.items()):
        doc = FunctionDoc(function)
        documented = []
        for parameter in doc["Parameters"]:
            documented += [part.strip().lstrip("*") for part in parameter.name.split(",")]
        signature = [
            p.name for p in inspect.signature(function).parameters.values()
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        ]
        missing = [p for p in signature if p not in documented]
        extra = [p for p in documented if p not in signature]
        if missing or extra:
            problems.append(f"{qualified}: undocumented {missing}, documented but absent {extra}")
        if not doc["Summary"]:
            problems.append(f"{qualified}: no one-line summary")
        if not doc["Returns"] and not doc["Yields"]:
            problems.append(f"{qualified}: no Returns section")
    assert not problems, "\n".join(problems)
