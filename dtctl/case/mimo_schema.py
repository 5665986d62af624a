"""Shape rules of a case with several inputs and outputs (issue 17; docs/mimo.md).

A SISO case gives ``input:`` and one ``output:`` expression; a MIMO case gives
``inputs: [u1, ..., um]``, ``output:`` a list of m expressions,
``tracking.poles`` a list of m lists (one per output), ``reference`` (when
given) a list of m references and ``mechanics.input_map`` a matrix with one
column per input.  The checks here need no symbolic work; they are called by
the schema's model validator, so their messages carry the key path.
"""

from __future__ import annotations


def is_mimo_spec(spec) -> bool:
    """Whether a validated case spec uses ``inputs`` (several inputs and outputs)."""
    return getattr(spec, "inputs", None) is not None


def check_mimo_shape(spec) -> None:
    """Raise ValueError when the SISO/MIMO keys of ``spec`` do not agree.

    Parameters
    ----------
    spec : CaseSpec
        The case being validated.

    Raises
    ------
    ValueError
        Naming the key and what was expected.
    """
    if (spec.input is None) == (spec.inputs is None):
        raise ValueError("give exactly one of 'input' (one input) or 'inputs' (a list, several inputs)")
    if spec.inputs is None:
        _check_siso(spec)
        return
    m = len(spec.inputs)
    if len(set(spec.inputs)) != m:
        raise ValueError(f"'inputs' lists a name twice: {spec.inputs}")
    if not isinstance(spec.output, list) or len(spec.output) != m:
        raise ValueError(f"'output' must be a list of {m} expressions (one controlled output per input)")
    poles = spec.tracking.poles
    if not all(isinstance(entry, list) for entry in poles) or len(poles) != m:
        raise ValueError(f"'tracking.poles' must be a list of {m} lists of poles (one list per output)")
    _check_references(spec.reference, m, "reference")
    for name, scenario in spec.scenarios.items():
        _check_references(scenario.reference, m, f"scenarios.{name}.reference")
        for key in ("kp", "kd"):
            gains = getattr(scenario, key)
            if isinstance(gains, list) and len(gains) != m:
                raise ValueError(f"'scenarios.{name}.{key}' must be a number or a list of {m} gains (one per joint)")
    if spec.mechanics is not None:
        rows = spec.mechanics.input_map
        if not all(isinstance(row, list) and len(row) == m for row in rows):
            raise ValueError(f"'mechanics.input_map' must be a matrix with one row per position and {m} columns (one per input)")


def _check_siso(spec) -> None:
    if isinstance(spec.output, list):
        raise ValueError("a list of outputs needs 'inputs' (as many inputs as outputs); one input takes one 'output' expression")
    if any(isinstance(entry, list) for entry in spec.tracking.poles):
        raise ValueError("'tracking.poles' lists of lists are for several outputs ('inputs'); give one list of poles")
    if isinstance(spec.reference, list) or any(isinstance(s.reference, list) for s in spec.scenarios.values()):
        raise ValueError("a list of references is for several outputs ('inputs'); give one reference")
    for name, scenario in spec.scenarios.items():
        if isinstance(scenario.kp, list) or isinstance(scenario.kd, list):
            raise ValueError(f"'scenarios.{name}': lists of PD gains are for several joints ('inputs'); give one kp and one kd")
    if spec.mechanics is not None and any(isinstance(row, list) for row in spec.mechanics.input_map):
        raise ValueError("'mechanics.input_map' as a matrix is for several inputs ('inputs'); give one entry per position")


def _check_references(reference, m: int, path: str) -> None:
    if reference is not None and (not isinstance(reference, list) or len(reference) != m):
        raise ValueError(f"'{path}' must be a list of {m} references (one per output)")
