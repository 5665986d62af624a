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

    @property
    def is_refusal(self) -> bool:
        """True when every issue is about a command-line option (``--attraction``, ``--grid`` ...), not the file.

        The file was accepted; what the options ask cannot be done with it (an unstable
        linearization for ``--attraction``, a grid axis the case does not have).  An issue
        names an option by its path (``"--grid"``) or, with an empty path, by its message
        (``"--mu: ..."``).  The exit status is the same (2, bad input); only the header differs.
        """
        return all(issue.path.startswith("--") or (not issue.path and issue.message.startswith("--")) for issue in self.issues)

    def render(self) -> str:
        """Human-readable text: the file and ``invalid case file`` (or ``refused``, :attr:`is_refusal`), then one line per issue."""
        lines = [f"{self.file}: {'refused' if self.is_refusal else 'invalid case file'}"]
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


# --- Refusal kinds added for issue 18 (docs/errors.md): one type per kind, exit status chosen by the CLI.


class UsageError(DtctlError, ValueError):
    """A command-line value or option that cannot be accepted (exit status 2).

    Parameters
    ----------
    option : str
        The option or argument, e.g. ``"--out"`` or ``"--scheduler"``.
    message : str
        What is wrong and what was expected.
    """

    def __init__(self, option: str, message: str):
        self.option = str(option)
        self.message = str(message)
        super().__init__(f"{self.option}: {self.message}")


class OutputError(UsageError, OSError):
    """An output folder or file that cannot be written (read-only, under a file, too long; exit 2).

    Also an ``OSError``, so that library callers catching file-system errors keep working.
    """


class ModelError(DtctlError):
    """A valid case whose model fails a check that needs the model (exit status 1).

    Raised before a simulation starts: B = 0 at the equilibrium, no relative
    degree at the equilibrium, a singular mass matrix.

    Parameters
    ----------
    file : str
        The case file.
    path : str
        The key path the problem is attributed to.
    message : str
        What is wrong.
    """

    def __init__(self, file: str, path: str, message: str):
        self.file = str(file)
        self.path = str(path)
        self.message = str(message)
        super().__init__(f"{self.file}: {self.path}: {self.message}" if self.path else f"{self.file}: {self.message}")


class BudgetError(DtctlError):
    """Symbolic or numeric work that would exceed its time or size budget (exit status 1).

    The message names the expression (shortened) and the budget, and the
    option or environment variable that raises it.
    """


class FolderLockedError(DtctlError):
    """An output folder another dtctl process is writing into (exit status 1)."""


class SchedulerError(DtctlError):
    """A dask scheduler that does not answer (exit status 1); the message names the address and the wait."""
