"""sympy's ``xreplace``, ``free_symbols`` and ``diff`` with each distinct subexpression visited once.

The models of the flexible arms (M(x)^-1 by ``LUsolve``, then composed with the
outputs) are DAGs of a few thousand distinct nodes whose trees have millions:
``expr.xreplace``, ``expr.free_symbols`` and ``sympy.diff`` walk the tree
(``Derivative.__new__`` even takes ``free_symbols`` of every subexpression it
differentiates, and sympy's cache holds 1000 entries).  The functions here give
the *same* sympy objects - they apply the same rule to each node, in the same
order, and build the result with the same constructors - memoized per distinct
node:

* :func:`xreplace` is ``Basic._xreplace`` with a memo;
* :func:`free_symbols` is ``Basic.free_symbols`` (the union over the arguments)
  with a memo, and the node's own ``free_symbols`` for classes that define
  theirs (``Symbol``, ``Derivative``, ...);
* :func:`diff` reproduces ``Derivative(expr, x)`` (``sympy.diff(expr, x)``)
  node by node for the classes whose rule it copies: symbols and numbers,
  ``Add._eval_derivative``, ``Mul._eval_derivative_n_times`` (Leibniz' rule for
  one derivative), ``Pow._eval_derivative`` and ``Function._eval_derivative``
  (``sin``, ``cos``, ``exp``, ``tanh``, ... that do not override it).  An
  expression with any other node is differentiated by ``sympy.diff`` itself.

``tests/test_mimo_dag.py`` checks every function against sympy's on the arms'
expressions and on random expressions (equal as sympy objects, hence printed
identically).
"""

from __future__ import annotations

import sympy
from sympy.core.basic import Basic
from sympy.core.function import Function
from sympy.ntheory.multinomial import multinomial_coefficients_iterator

_BASIC_FREE_SYMBOLS = Basic.free_symbols
_BASIC_XREPLACE = Basic._xreplace
_BASIC_N_TIMES = Basic._eval_derivative_n_times


def _postorder(expr, known=()):
    """The distinct nodes of ``expr`` not in ``known``, children before parents (iterative: no recursion limit)."""
    order, visited = [], set()
    stack = [(expr, False)]
    while stack:
        node, ready = stack.pop()
        if ready:
            order.append(node)
            continue
        if node in visited or node in known:
            continue
        visited.add(node)
        stack.append((node, True))
        stack.extend((a, False) for a in reversed(getattr(node, "args", ())) if a not in visited and a not in known)
    return order


def free_symbols(expr, memo: dict | None = None) -> set:
    """``expr.free_symbols``, each distinct node once.

    Parameters
    ----------
    expr : sympy.Basic
    memo : dict, optional
        Node -> frozenset of its free symbols, kept between calls on related expressions.

    Returns
    -------
    set
    """
    memo = {} if memo is None else memo
    for node in _postorder(expr, memo):
        if type(node).free_symbols is _BASIC_FREE_SYMBOLS:
            memo[node] = frozenset().union(*(memo[a] for a in node.args))
        else:
            memo[node] = frozenset(node.free_symbols)
    return set(memo[expr])


def xreplace(expr, rule: dict):
    """``expr.xreplace(rule)``, each distinct node once.

    Parameters
    ----------
    expr : sympy.Basic
    rule : dict
        Node -> replacement.

    Returns
    -------
    sympy.Basic
    """
    if expr in rule:
        return rule[expr]
    if not rule:
        return expr
    done: dict = {}  # node -> (replacement, changed), as Basic._xreplace returns
    for node in _postorder(expr):
        if node in rule:
            done[node] = (rule[node], True)
        elif type(node)._xreplace is not _BASIC_XREPLACE:
            done[node] = node._xreplace(rule)
        else:
            args, changed = [], False
            for a in node.args:
                if getattr(a, "_xreplace", None) is not None:
                    new, flag = done[a]
                    args.append(new if flag else a)  # unchanged: ``a`` itself, as Basic._xreplace returns it
                    changed |= flag
                else:
                    args.append(a)
            done[node] = (node.func(*args), True) if changed else (node, False)
    return done[expr][0]


def _rule(node):
    """Which of sympy's derivative rules ``node``'s class uses (None: one this module does not copy)."""
    cls = type(node)
    if node.is_Symbol or node.is_Number:
        return "atom"
    n_times, once = getattr(cls, "_eval_derivative_n_times", None), getattr(cls, "_eval_derivative", None)
    if n_times is sympy.Mul._eval_derivative_n_times:
        return "mul"
    if n_times is not _BASIC_N_TIMES:
        return None
    if once is sympy.Add._eval_derivative:
        return "add"
    if once is sympy.Pow._eval_derivative:
        return "pow"
    if isinstance(node, Function) and once is Function._eval_derivative and cls.fdiff is not Function.fdiff:
        return "function"
    return None


def diff(expr, symbol, memo: dict | None = None):
    """``sympy.diff(expr, symbol)`` for one symbol, each distinct node once.

    Parameters
    ----------
    expr : sympy.Expr
    symbol : sympy.Symbol
    memo : dict, optional
        Node -> frozenset of free symbols (:func:`free_symbols`' memo), shared between calls.

    Returns
    -------
    sympy.Expr
        The same object ``sympy.diff(expr, symbol)`` returns.
    """
    expr = sympy.sympify(expr, strict=True)  # a sympy object built by dtctl, never case text
    if not isinstance(symbol, sympy.Symbol):
        return sympy.diff(expr, symbol)
    memo = {} if memo is None else memo
    free_symbols(expr, memo)
    if symbol not in memo[expr]:
        return sympy.S.Zero
    nodes = [node for node in _postorder(expr) if symbol in memo[node]]
    if any(_rule(node) is None for node in nodes):
        return sympy.diff(expr, symbol)
    zero = sympy.S.Zero
    d: dict = {}

    def of(node):
        return d[node] if symbol in memo[node] else zero

    for node in nodes:
        rule = _rule(node)
        if rule == "atom":
            d[node] = sympy.S.One  # a symbol containing ``symbol`` is ``symbol``
        elif rule == "add":  # Add._eval_derivative
            d[node] = node.func(*[of(a) for a in node.args])
        elif rule == "mul":  # Mul._eval_derivative_n_times(s, 1): general Leibniz rule
            args = node.args
            terms = []
            for kvals, c in multinomial_coefficients_iterator(len(args), 1):
                p = sympy.Mul(*[of(arg) if k else arg for k, arg in zip(kvals, args)])
                terms.append(c * p)
            d[node] = sympy.Add(*terms)
        elif rule == "pow":  # Pow._eval_derivative
            dbase, dexp = of(node.base), of(node.exp)
            d[node] = node * (dexp * sympy.log(node.base) + dbase * node.exp / node.base)
        else:  # Function._eval_derivative
            terms = []
            for i, a in enumerate(node.args, start=1):
                da = of(a)
                if da.is_zero:
                    continue
                try:
                    df = node.fdiff(i)
                except sympy.ArgumentIndexError:
                    df = Function.fdiff(node, i)
                terms.append(df * da)
            d[node] = sympy.Add(*terms)
    return d[expr]


def jacobian(exprs, variables, memo: dict | None = None) -> sympy.Matrix:
    """``sympy.Matrix(exprs).jacobian(variables)`` (entry (i, j) = ``exprs[i].diff(variables[j])``) by :func:`diff`.

    Parameters
    ----------
    exprs : sequence of sympy.Expr, length m
    variables : sequence of sympy.Symbol, length n
    memo : dict, optional
        Free symbols per node (:func:`free_symbols`), shared by the entries.

    Returns
    -------
    sympy.Matrix, shape (m, n)
    """
    exprs, variables = list(exprs), list(variables)
    memo = {} if memo is None else memo
    return sympy.Matrix(len(exprs), len(variables), lambda i, j: diff(exprs[i], variables[j], memo))
