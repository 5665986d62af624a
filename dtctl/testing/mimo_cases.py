"""Generated cases with several inputs, for tests and benchmarks of the MIMO loop (issue 17)."""

from __future__ import annotations

__all__ = ["chain_case"]


def chain_case(m: int, g: int = 2, p: int = 1) -> str:
    """The text of a discrete MIMO case: m channels of g states each, p unknown parameters.

    Channel i has states x<i>_1 .. x<i>_g, x<i>_s(k+1) = x<i>_(s+1) for s < g and
    x<i>_g(k+1) = 0.5 x<i>_g + th_j sin(x<i>_1) + u_i + 0.2 u_(i+1) (j = (i - 1) mod p + 1,
    u_(m+1) = u_1), output y_i = x<i>_1: relative degree g per channel, decoupling matrix
    I + 0.2 (cyclic shift), nonsingular for every m; n = m g states, no internal dynamics.
    Tracking poles 0.5, a sine reference per output, RLS, scenarios ``nominal`` and ``adaptive``
    (true th = 0.35 against 0.3), 100 steps.

    Parameters
    ----------
    m : int
        Inputs (and outputs), at least 2.
    g : int
        States per channel (the relative degree).
    p : int
        Unknown parameters th1 .. thp.

    Returns
    -------
    str
        YAML text (``dtctl.case.loader.load_case`` of a file holding it).
    """
    states = [f"x{i}_{s}" for i in range(1, m + 1) for s in range(1, g + 1)]
    lines = []
    for i in range(1, m + 1):
        lines += [f"  x{i}_{s}: x{i}_{s + 1}" for s in range(1, g)]
        lines.append(f"  x{i}_{g}: 0.5*x{i}_{g} + th{(i - 1) % p + 1}*sin(x{i}_1) + u{i} + 0.2*u{i % m + 1}")
    params = "\n".join(f"  th{k}: {{value: 0.3, unknown: true}}" for k in range(1, p + 1))
    refs = "\n".join(f"- {{type: sines, terms: [{{amplitude: 0.1, period: {40 + 10 * i}}}]}}" for i in range(m))
    poles = "[" + ", ".join(["[" + ", ".join(["0.5"] * g) + "]"] * m) + "]"
    truth = ", ".join(f"th{k}: 0.35" for k in range(1, p + 1))
    return (f"name: chain{m}x{g}p{p}\nkind: discrete\nstates: [{', '.join(states)}]\ninputs: [{', '.join(f'u{i}' for i in range(1, m + 1))}]\n"
            f"parameters:\n{params}\ndynamics:\n" + "\n".join(lines) + f"\noutput: [{', '.join(f'x{i}_1' for i in range(1, m + 1))}]\n"
            f"tracking:\n  poles: {poles}\nreference:\n{refs}\nestimator: {{type: rls, P0: 100, R: 1}}\n"
            f"scenarios:\n  nominal: {{controller: nominal, steps: 100}}\n  adaptive: {{controller: adaptive, steps: 100, truth: {{{truth}}}}}\n")
