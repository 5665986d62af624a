"""Sweep definition files (``sweeps/*.yaml``), run with ``dtctl sweep --spec FILE``.

Keys (unknown keys are errors)::

    title: Table 4.1, beta1 x T, ZOH plant         # optional
    notes: what the thesis claims ...              # optional, copied into sweep.html
    case: ../cases/flexlink.yaml                   # relative to the sweep file
    scenario: fig4.8
    grids:                                         # in grid order (the first is x in the heatmap)
      beta1: 0.2:1.8:33                            # START:STOP:COUNT, or a list [a, b, c], or one number
      T: [0.005]
    steps: 400                                     # or duration: 10.0 (seconds; round(10 / T) samples per cell)
    plant: zoh                                     # optional override of the scenario's plant
    batch: 500                                     # optional cells per batch
    engine: auto                                   # optional: auto, numpy or numba
    refine: {beta1: 0.001, T: 0.0001}              # optional bisection of the frontiers: a tolerance per
                                                   # axis, or one number for every axis
    metric: max_error                              # the heatmap's metric
    marks: [{axis: T, value: 0.0229, label: "thesis: T < 0.0229"}]
    out: reports/sweeps/table4.1-zoh               # optional default output folder (relative to the cwd)
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
)

from dtctl.case.checks import number_issues, resolve_inside
from dtctl.case.validation_errors import issues_from_validation
from dtctl.case.yaml_io import StrictLoader, describe_yaml_error
from dtctl.errors import CaseIssue
from dtctl.sweep.grid import SweepInputError, axis_from_values, parse_values
from dtctl.sweep.plan import SweepDefinition

Number = StrictInt | StrictFloat

MAX_SPEC_BYTES = 200_000
"""Largest sweep file accepted."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MarkSpec(_Strict):
    """``marks[]`` - a published bound drawn over the map."""

    axis: StrictStr
    value: Number
    label: StrictStr = ""


class SweepFileSpec(_Strict):
    """A whole sweep file."""

    title: StrictStr = ""
    notes: StrictStr = ""
    case: StrictStr
    scenario: StrictStr
    grids: dict[StrictStr, StrictStr | Number | list[Number]] = Field(min_length=1)
    steps: StrictInt | None = Field(default=None, gt=0, le=10_000_000)
    duration: Number | None = Field(default=None, gt=0)
    plant: Literal["discrete", "zoh", "zoh-reference"] | None = None
    batch: StrictInt | None = Field(default=None, gt=0, le=100_000)
    engine: Literal["auto", "numpy", "numba"] = "auto"
    refine: Annotated[Number, Field(gt=0)] | dict[StrictStr, Annotated[Number, Field(gt=0)]] | None = None
    metric: StrictStr = "max_error"
    marks: list[MarkSpec] = Field(default_factory=list)
    out: StrictStr | None = None


def load_sweep_file(path) -> tuple[SweepDefinition, SweepFileSpec]:
    """Read and check a sweep file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    definition : SweepDefinition
        With the case path resolved against the sweep file's folder.
    spec : SweepFileSpec
        The file as validated (``out`` and ``refine`` are read from it by the caller).

    Raises
    ------
    SweepInputError
        Naming the file, the key path and what was expected.
    """
    file = str(path)
    path = Path(path)
    try:
        if not path.is_file():
            raise SweepInputError(file, [CaseIssue("", "no such file (expected a YAML sweep file)")])
        size = path.stat().st_size
    except OSError as exc:
        raise SweepInputError(file, [CaseIssue("", f"cannot read the file: {exc.strerror or type(exc).__name__}")]) from None
    if size > MAX_SPEC_BYTES:
        raise SweepInputError(file, [CaseIssue("", f"larger than {MAX_SPEC_BYTES} bytes")])
    try:
        document = yaml.load(path.read_text(encoding="utf-8"), Loader=StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise SweepInputError(file, [CaseIssue("", f"malformed YAML: {describe_yaml_error(exc)}")]) from None
    except UnicodeDecodeError as exc:
        raise SweepInputError(file, [CaseIssue("", f"not UTF-8 text (byte {exc.start}); expected a YAML sweep file")]) from None
    except RecursionError:
        raise SweepInputError(file, [CaseIssue("", "malformed YAML: nested too deeply")]) from None
    except OSError as exc:
        raise SweepInputError(file, [CaseIssue("", f"cannot read the file: {exc.strerror or type(exc).__name__}")]) from None
    if not isinstance(document, dict):
        raise SweepInputError(file, [CaseIssue("", "expected a mapping with keys case, scenario, grids, ...")])
    issues = number_issues(document)
    if issues:
        raise SweepInputError(file, issues)
    try:
        spec = SweepFileSpec.model_validate(document)
    except ValidationError as exc:
        raise SweepInputError(file, issues_from_validation(exc, SweepFileSpec)) from None
    axes = []
    for name, value in spec.grids.items():
        source = f"{file}: grids.{name}"
        if isinstance(value, str):
            axes.append(parse_values(name, value, source))
        else:
            axes.append(axis_from_values(name, value if isinstance(value, list) else [value], source))
    names = [a.name for a in axes]
    for i, mark in enumerate(spec.marks):
        if mark.axis not in names:
            raise SweepInputError(file, [CaseIssue(f"marks[{i}].axis", f"'{mark.axis}' is not a grid axis ({', '.join(names)})")])
    if spec.refine is None:
        refine = ()
    elif isinstance(spec.refine, dict):
        refine = tuple((name, float(tol)) for name, tol in spec.refine.items())
    else:
        refine = (("*", float(spec.refine)),)
    for name, _ in refine:
        if name != "*" and name not in names:
            raise SweepInputError(file, [CaseIssue(f"refine.{name}", f"'{name}' is not a grid axis ({', '.join(names)})")])
    case, problem = resolve_inside(path, spec.case, levels_up=1)
    if problem is not None:
        raise SweepInputError(file, [CaseIssue("case", problem)])
    try:
        case = case.relative_to(Path.cwd())  # shorter in messages and manifests
    except ValueError:
        pass
    definition = SweepDefinition(
        case=str(case),
        scenario=spec.scenario,
        axes=tuple(axes),
        steps=spec.steps,
        duration=None if spec.duration is None else float(spec.duration),
        plant=spec.plant,
        batch=spec.batch,
        engine=spec.engine,
        refine=refine,
        metric=spec.metric,
        title=spec.title,
        notes=spec.notes,
        marks=tuple({"axis": m.axis, "value": float(m.value), "label": m.label} for m in spec.marks),
    )
    return definition, spec
