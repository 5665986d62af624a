"""Exceptions of dtctl.

Library code raises these; only the CLI turns them into exit statuses
(2 for bad input, 1 for a failed analysis).
"""

from __future__ import annotations

from dataclasses import dataclass


class DtctlError(Exception):
    """Base class of every error dtctl raises on purpose."""


@dataclass(frozen=True)
class CaseIssue:
    """One problem found in a case file.

    Parameters
    ----------
    path : str
        Key path inside the case file, e.g. ``"dynamics.x3"`` or
        ``"tracking.poles[1]"``; ``""`` for the whole file.
    message : str
        What is wrong and what was expected.
    """

    path: str
    message: str

    def render(self) -> str:
        """Return ``"path: message"`` (or just the message at the top level)."""
        return f"{self.path}: {self.message}" if self.path else self.message


class CaseError(DtctlError, ValueError):
    """A case file that cannot be accepted.

    Parameters
    ----------
    file : str
        The case file's path as given by the user.
    issues : list of CaseIssue
        Every problem found (at least one).
    """

    def __init__(self, file: str, issues: list[CaseIssue]):
        self.file = str(file)
        self.issues = list(issues)
        super().__init__(self.render())

    @classmethod
    def single(cls, file: str, path: str, message: str) -> "CaseError":
        """Build an error with a single issue."""
        return cls(file, [CaseIssue(path, message)])

    def render(self) -> str:
        """Human-readable text: the file, then one line per issue."""
        lines = [f"{self.file}: invalid case file"]
        lines += [f"  {issue.render()}" for issue in self.issues]
        return "\n".join(lines)


class ExpressionError(DtctlError, ValueError):
    """An expression string that is not accepted (raised without file context).

    The loader catches it and re-raises it as a :class:`CaseError` carrying
    the file name and the key path.
    """


class AnalysisError(DtctlError):
    """The structural analysis cannot proceed (e.g. no relative degree within n steps)."""


class SolverError(DtctlError):
    """A numerical solver failed or returned an uncertified answer."""
