"""Plain-words glosses of the thesis's equation, definition and figure numbers cited in reports.

A report cites "eq 2.25" where the reader wants to know what it is; each
citation is written as the number followed by these few words.
"""

from __future__ import annotations

GLOSSES = {
    "Definition 2.1": "relative degree: the first step at which u reaches y",
    "Definition 3.1": "zero dynamics: the internal motion while y is held at zero",
    "eq 2.3": "the output g steps ahead, S(x, u)",
    "eq 2.7": "the regressor: the model written linear in the unknown parameters",
    "eqs 2.8-2.9": "recursive least squares",
    "eq 2.14": "the linearizing law with the estimated parameters",
    "eq 2.18": "the companion matrix of the tracking error",
    "eq 2.25": "the Lyapunov equation A'LA - L + I = -Q of the tracking error",
    "eqs 2.38-2.40": "the stability theorem's constants and its steady-state error bound",
    "eq 2.40": "the steady-state error bound of the stability theorem",
    "eq 3.38": "the zero dynamics of the section 3.5 example",
    "eq 4.5": "the forward-Euler model Sigma1",
    "eq 4.8": "the second-order Taylor model Sigma2",
    "eq 4.13": "the internal coordinates of the flexible link",
    "eq 4.48": "the Jury bound on beta1 of the flexible link",
    "eq 5.14": "the normalized projection estimator",
    "Figures 2.2/3.1/4.4": "the thesis's plots of a closed-loop run",
}
"""Citation -> a short gloss."""


def gloss(citation: str) -> str:
    """``citation`` followed by its gloss in parentheses (the citation alone when none is known).

    Parameters
    ----------
    citation : str
        E.g. ``"eq 2.25"``.

    Returns
    -------
    str
    """
    words = GLOSSES.get(citation)
    return f"{citation} ({words})" if words else citation
