"""The traced numpy backend: a step function run once on tracer arrays, emitted as grouped numpy operations.

The numpy binding (:func:`dtctl.sim.step.lang.numpy_namespace`) runs a step
function's index loops in Python, one numpy call per scalar operation on
(B,)-vectors: about 500 calls per RLS step at p = r = 4.  This module makes a
faster numpy function *from the same definition* (docs/architecture.md):

1. **Trace.**  The step function is re-bound over :func:`tracer_namespace` and
   called once on :class:`TracedArray` arguments.  Reading ``P[i, k]`` gives a
   :class:`Node` of a dataflow graph, writing records the node; arithmetic,
   comparisons and the :data:`~dtctl.sim.step.lang.MATH_NAMES` make nodes.
   Ints and bools are static (part of the key: the loops unroll); a Python
   ``if`` on a node, or a model function, raises :class:`NotTraceable`.
2. **Schedule.**  Each node gets its ASAP level; nodes of the same level and
   the same operation on operands of the same kind (batch vector, shared
   scalar, constant) and dtype form one group.
3. **Emit.**  One Python function of numpy calls: per group one ufunc on
   stacked (G, B) operands, views of persistent value buffers where the rows
   are evenly spaced and gathers by precomputed index arrays otherwise, written
   into the buffers with ``out=``.  The arguments' elements are loaded by one
   gather per argument and the written elements stored back by one fancy
   assignment per argument.

Every node is the same IEEE operation on the same operands as in the numpy
binding (same ufunc, same operand dtypes, same constants, a cast where the
binding's assignment into an array casts), so the results are bit for bit the
binding's; tests/test_step_trace.py checks it and that a perturbed emitted
operation is caught.  :class:`TracedFunction` keeps one program per thread and
call signature (static ints, shapes, dtypes) in a dict its caller owns, and
falls back to the plain binding for a signature that is not traceable.
"""

from __future__ import annotations

import threading

import numpy as np

from dtctl.sim.step import lang

__all__ = ["NotTraceable", "TracedFunction", "trace", "tracer_namespace"]


class NotTraceable(Exception):
    """The step function depends on a traced value in Python control flow (or calls a model function)."""


_UFUNC_NAMES = {
    np.add: "add", np.subtract: "subtract", np.multiply: "multiply", np.true_divide: "true_divide",
    np.negative: "negative", np.less: "less", np.less_equal: "less_equal", np.greater: "greater",
    np.greater_equal: "greater_equal", np.equal: "equal", np.not_equal: "not_equal",
    np.logical_and: "logical_and", np.logical_or: "logical_or", np.logical_not: "logical_not",
    np.abs: "absolute", np.sqrt: "sqrt", np.exp: "exp", np.log: "log", np.sin: "sin", np.cos: "cos",
    np.tanh: "tanh", np.rint: "rint", np.floor: "floor", np.isfinite: "isfinite", np.isnan: "isnan",
}


class _Operators:
    """Python's operators on traced values, as the numpy ufuncs the binding would call."""

    __array_ufunc__ = None  # numpy scalars defer to the reflected operators below

    def __add__(self, other):
        return _apply(np.add, self, other)

    def __radd__(self, other):
        return _apply(np.add, other, self)

    def __sub__(self, other):
        return _apply(np.subtract, self, other)

    def __rsub__(self, other):
        return _apply(np.subtract, other, self)

    def __mul__(self, other):
        return _apply(np.multiply, self, other)

    def __rmul__(self, other):
        return _apply(np.multiply, other, self)

    def __truediv__(self, other):
        return _apply(np.true_divide, self, other)

    def __rtruediv__(self, other):
        return _apply(np.true_divide, other, self)

    def __neg__(self):
        return _apply(np.negative, self)

    def __abs__(self):
        return _apply(np.abs, self)

    def __lt__(self, other):
        return _apply(np.less, self, other)

    def __le__(self, other):
        return _apply(np.less_equal, self, other)

    def __gt__(self, other):
        return _apply(np.greater, self, other)

    def __ge__(self, other):
        return _apply(np.greater_equal, self, other)

    def __eq__(self, other):
        return _apply(np.equal, self, other)

    def __ne__(self, other):
        return _apply(np.not_equal, self, other)

    __hash__ = object.__hash__

    def __bool__(self):
        raise NotTraceable("a traced value decides a Python branch (use select)")

    def __index__(self):
        raise NotTraceable("a traced value is used as an index")


class Node(_Operators):
    """One value of the dataflow graph: per run (``kind`` 'b'), shared by the runs ('s') or a Python float ('w').

    Attributes
    ----------
    op : str or ufunc
        ``'load'`` (an argument's element), ``'where'``, ``'cast'``, ``'fill'`` or a numpy ufunc.
    operands : tuple
        Nodes or constants (numpy scalars).
    kind : str
    dtype : numpy dtype
    """

    __slots__ = ("graph", "op", "operands", "kind", "dtype", "level", "row", "source")

    def __init__(self, graph, op, operands, kind, dtype, source=None):
        self.graph, self.op, self.operands, self.kind, self.dtype = graph, op, operands, kind, np.dtype(dtype)
        self.source = source  # (argument, index) of a load
        self.level = 1 + max((o.level for o in operands if isinstance(o, Node)), default=-1)
        self.row = None
        graph.nodes.append(self)

    def sample(self):
        """A value of this node's kind and dtype (for numpy's promotion rules)."""
        if self.kind == "b":
            return np.ones(1, self.dtype)
        if self.kind == "w":
            return 1.0
        return self.dtype.type(1)


class _Graph:
    def __init__(self):
        self.nodes = []


def _value(x):
    return x.value() if isinstance(x, TracedArray) else x


def _apply(op, *operands):
    """The node of ``op(*operands)``, or the constant when no operand is traced."""
    operands = tuple(_value(o) for o in operands)
    nodes = [o for o in operands if isinstance(o, Node)]
    if not nodes:
        return np.where(*operands) if op == "where" else op(*operands)
    for o in operands:
        if not isinstance(o, (Node, np.generic, bool, int, float)):
            raise NotTraceable(f"operand of type {type(o).__name__}")
    samples = [o.sample() if isinstance(o, Node) else o for o in operands]
    with np.errstate(all="ignore"):
        result = np.where(*samples) if op == "where" else op(*samples)
    kinds = {o.kind for o in nodes}
    if kinds == {"w"}:
        raise NotTraceable("arithmetic on Python floats only")
    kind = "b" if "b" in kinds else "s"
    return Node(nodes[0].graph, op, operands, kind, np.asarray(result).dtype)


def _caster(dtype):
    target = np.dtype(dtype)

    def cast(x):
        x = _value(x)
        if not isinstance(x, Node):
            return target.type(x)
        if x.kind == "w":
            raise NotTraceable("a cast of a Python float argument")
        return Node(x.graph, "cast", (x,), x.kind, target)

    return cast


class TracedArray(_Operators):
    """An argument array during a trace: its elements are nodes (read) and are recorded (written).

    Indexing with one int fewer than ``ndim`` gives a per-run element (batch-last
    arrays), with ``ndim`` ints a shared one (e.g. the RLS weight R).
    """

    def __init__(self, graph, position, array):
        self.graph, self.position, self.shape, self.dtype = graph, position, array.shape, array.dtype
        self.current = {}  # index -> node
        self.loads = {}
        self.written = {}  # index -> node, in order of first write

    def _index(self, index):
        index = index if isinstance(index, tuple) else (index,)
        if not all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in index):
            raise NotTraceable("an array is indexed by something other than ints")
        index = tuple(int(i) for i in index)
        extra = len(self.shape) - len(index)
        if extra not in (0, 1):
            raise NotTraceable(f"indexing {len(index)} of {len(self.shape)} axes")
        for i, size in zip(index, self.shape):
            if not -size <= i < size:
                raise IndexError(f"index {index} out of bounds for shape {self.shape}")
        index = tuple(i % size for i, size in zip(index, self.shape))
        return index, ("b" if extra == 1 else "s")

    def __getitem__(self, index):
        index, kind = self._index(index)
        if index not in self.current:
            node = Node(self.graph, "load", (), kind, self.dtype, source=(self.position, index))
            self.loads[index] = node
            self.current[index] = node
        return self.current[index]

    def __setitem__(self, index, value):
        index, kind = self._index(index)
        if kind != "b":
            raise NotTraceable("a write to a shared element")
        value = _value(value)
        if not isinstance(value, Node):
            value = Node(self.graph, "fill", (self.dtype.type(value),), "b", self.dtype)
        elif value.kind == "w":
            raise NotTraceable("a Python float argument written to an array")
        elif value.kind != "b" or value.dtype != self.dtype:  # the assignment's broadcast and cast
            value = Node(self.graph, "cast", (value,), "b", self.dtype)
        self.current[index] = value
        self.written[index] = value

    def value(self):
        """The whole array as a value (a (B,) argument used as a vector)."""
        return self[()]

    def __len__(self):
        raise NotTraceable("len() of a traced array")

    def __iter__(self):
        raise NotTraceable("iteration over a traced array")


def _traced_function(op):
    return lambda *args: _apply(op, *args)


def _refuse(name):
    def refuse(*args):
        raise NotTraceable(f"{name} is not traced")

    return refuse


def tracer_namespace(dtype=np.float64) -> dict:
    """The namespace of a trace: the numpy binding's names producing nodes.

    Parameters
    ----------
    dtype : numpy float type

    Returns
    -------
    dict
        Every name of :data:`~dtctl.sim.step.lang.MATH_NAMES`, the constants,
        and the model functions (which raise :class:`NotTraceable`).
    """
    binding = lang.numpy_namespace(dtype)
    space = {name: _traced_function(binding[name]) for name in lang.MATH_NAMES if name not in ("F", "D", "select")}
    space["select"] = _traced_function("where")
    space["F"] = _caster(dtype)
    space["D"] = _caster(np.float64)
    space.update({name: binding[name] for name in lang.CONSTANT_NAMES})
    space.update({name: _refuse(name) for name in lang.MODEL_NAMES})
    return space


def _classify(a):
    """'a' (array), 'i' (static int or bool), 's' (numpy scalar), 'w' (Python float) or None."""
    if isinstance(a, np.ndarray):
        return "a"
    if isinstance(a, (bool, np.bool_, int, np.integer)):
        return "i"
    if isinstance(a, np.generic):  # before float: np.float64 is a float
        return "s"
    if isinstance(a, float):
        return "w"
    return None


def _signature(args):
    """The key of a call: static ints and bools, array shapes and dtypes, scalar types (None: not traceable)."""
    key = []
    for a in args:
        kind = _classify(a)
        if kind == "a":
            key.append(("a", a.shape, a.dtype.str))
        elif kind == "i":
            key.append(("i", type(a).__name__, int(a)))
        elif kind == "s":
            key.append(("s", a.dtype.str))
        elif kind == "w":
            key.append(("w",))
        else:
            return None
    return tuple(key)


class _Emitter:
    """Turns a traced graph into one numpy function over persistent value buffers.

    Every value lives in a row of a buffer (one per kind and dtype, shape (rows, B),
    or (rows,) when B = 1: numpy's 1-D fast paths), allocated once per program;
    the operands and outputs of the emitted calls are views of the buffers made
    once (no slicing per call); other stacks are gathered by one index array.
    """

    def __init__(self, batch):
        self.batch = batch
        self.flat = batch == 1
        self.lines = []
        self.constants = {}
        self.views = {}  # (buffer, expression) -> name, made when the buffers exist
        self.buffers = {}  # buffer name -> [rows, width, dtype]

    def constant(self, value, prefix="c"):
        name = f"_{prefix}{len(self.constants)}"
        self.constants[name] = value
        return name

    @staticmethod
    def buffer(node):
        return f"V{node.kind}_{node.dtype.name}"

    def place(self, members):
        """New rows for ``members`` (one kind and dtype); the view of them."""
        name = self.buffer(members[0])
        entry = self.buffers.setdefault(name, [0, self.batch if members[0].kind == "b" else 1, members[0].dtype])
        start = entry[0]
        entry[0] += len(members)
        for offset, node in enumerate(members):
            node.row = start + offset
        return self.view(name, f"{start}:{start + len(members)}")

    def view(self, buffer, expression):
        key = (buffer, expression)
        if key not in self.views:
            self.views[key] = f"_v{len(self.views)}"
        return self.views[key]

    def rows(self, buffer, rows):
        """An expression of the stack of ``rows`` of ``buffer``: a view, or a gather."""
        if len(set(rows)) == 1:
            return self.view(buffer, f"{rows[0]}:{rows[0] + 1}")
        step = rows[1] - rows[0]
        if step > 0 and all(b - a == step for a, b in zip(rows, rows[1:])):
            return self.view(buffer, f"{rows[0]}:{rows[-1] + 1}:{step}")
        index = self.constant(np.array(rows, dtype=np.intp), "i")
        if self.flat:  # 1-D: numpy's fast path of a fancy index
            return f"{buffer}[{index}]"
        return f"{buffer}.take({index}, axis=0)"  # whole rows (a fancy index of (G, B) is several times slower)

    def operand(self, members, slot):
        first = members[0].operands[slot]
        if not isinstance(first, Node):
            return self.constant(first)
        if first.kind == "w":
            return f"a{first.source[0]}"
        return self.rows(self.buffer(first), [m.operands[slot].row for m in members])

    def build(self, body, head):
        """The function: buffers and views made, the source compiled."""
        space = {"np": np, **self.constants}
        for name, (rows, width, dtype) in self.buffers.items():
            space[name] = np.zeros((max(rows, 1),) if self.flat else (max(rows, 1), width), dtype)
        for (buffer, expression), name in self.views.items():
            array = space[buffer]
            space[name] = array.reshape(-1) if expression == "flat" else eval(f"array[{expression}]", {"array": array})  # noqa: S307
        source = "\n".join(head + body) + "\n"
        exec(compile(source, "<traced step function>", "exec"), space)  # noqa: S102 - emitted from the graph
        return space, source


def _slot_key(operand):
    if isinstance(operand, Node):
        return ("w", id(operand)) if operand.kind == "w" else (operand.kind, operand.dtype.char)
    return ("c", type(operand).__name__, repr(operand))


def trace(function, namespace_functions, args, dtype):
    """Trace ``function`` on ``args`` and return the emitted numpy function (and its source).

    Parameters
    ----------
    function : function
        A step function (from :data:`dtctl.sim.step.STEP_FUNCTIONS`).
    namespace_functions : iterable of function
        The step functions it may call (re-bound over the tracer namespace).
    args : tuple
        A call's arguments (arrays are only inspected for shape and dtype).
    dtype : numpy float type
        The backend's float type (``F``).

    Returns
    -------
    (callable, str)
        The function of the same arguments, and its source.

    Raises
    ------
    NotTraceable
    """
    graph = _Graph()
    arrays, traced_args = [], []
    for position, a in enumerate(args):
        kind = _classify(a)
        if kind == "a":
            traced = TracedArray(graph, position, a)
            arrays.append(traced)
            traced_args.append(traced)
        elif kind == "i":
            traced_args.append(a)
        elif kind == "w":
            traced_args.append(Node(graph, "load", (), "w", np.float64, source=(position, None)))
        elif kind == "s":
            traced_args.append(Node(graph, "load", (), "s", a.dtype, source=(position, None)))
        else:
            raise NotTraceable(f"argument {position} of type {type(a).__name__}")
    bound = lang.bind(namespace_functions, tracer_namespace(dtype))
    with np.errstate(all="ignore"):
        returned = getattr(bound, function.__name__)(*traced_args)
    returned = _value(returned)
    if returned is not None and not isinstance(returned, (Node, np.generic)):
        raise NotTraceable(f"returns {type(returned).__name__}")
    if isinstance(returned, Node) and returned.kind == "w":
        raise NotTraceable("returns a Python float argument")
    needed = _live(graph, arrays, returned)
    return _emit(function.__name__, graph, arrays, args, returned, needed)


def _live(graph, arrays, returned):
    """The nodes the stored elements and the result depend on."""
    roots = [n for a in arrays for index, n in a.written.items() if n is not a.loads.get(index)]
    if isinstance(returned, Node):
        roots.append(returned)
    live, stack = set(), list(roots)
    while stack:
        node = stack.pop()
        if id(node) in live:
            continue
        live.add(id(node))
        stack.extend(o for o in node.operands if isinstance(o, Node))
    return live


def _emit(name, graph, arrays, args, returned, live):
    em = _Emitter(_batch_size(arrays))
    body = em.lines
    last = ", 0" if em.flat else ""  # B = 1: the batch axis indexed away
    # loads: one fancy index per argument array, then the scalar arguments
    for a in arrays:
        loads = sorted(((index, n) for index, n in a.loads.items() if id(n) in live), key=lambda item: item[0])
        for kind in ("b", "s"):
            members = [n for _, n in loads if n.kind == kind]
            if not members:
                continue
            target = em.place(members)
            indices = [n.source[1] for n in members]
            if not indices[0]:
                body.append(f"    {target}[...] = a{a.position}")
                continue
            columns = ", ".join(em.constant(np.array(col, dtype=np.intp), "i") for col in zip(*indices))
            if kind == "b" and not em.flat:  # whole rows of the (elements, B) reshape (a copy if not contiguous)
                rows = em.constant(np.ravel_multi_index(tuple(np.array(col) for col in zip(*indices)), a.shape[:-1]).astype(np.intp), "i")
                body.append(f"    np.take(a{a.position}.reshape(-1, {em.batch}), {rows}, axis=0, out={target}, mode=\"clip\")")
            elif kind == "b":
                body.append(f"    {target}[...] = a{a.position}[{columns}{last}]")
            else:
                body.append(f"    {target}[{'...' if em.flat else ':, 0'}] = a{a.position}[{columns}]")
    for node in graph.nodes:
        if node.op == "load" and node.kind == "s" and node.source[1] is None and id(node) in live:
            target = em.place([node])
            body.append(f"    {target}[{'0' if em.flat else '0, 0'}] = a{node.source[0]}")
    # the operations, level by level, grouped
    groups = {}
    for node in graph.nodes:
        if node.op == "load" or id(node) not in live:
            continue
        key = (node.level, node.op if isinstance(node.op, str) else _UFUNC_NAMES[node.op], node.kind, node.dtype.name,
               tuple(_slot_key(o) for o in node.operands))
        groups.setdefault(key, []).append(node)
    ops = 0
    for key in sorted(groups, key=lambda k: k[0]):
        members = groups[key]
        op = key[1]
        operands = [em.operand(members, slot) for slot in range(len(members[0].operands))]
        target = em.place(members)
        if op == "where":  # np.where(c, a, b) as two copies (the same values, faster on small arrays)
            body.append(f"    np.copyto({target}, {operands[2]})")
            body.append(f"    np.copyto({target}, {operands[1]}, where={operands[0]})")
        elif op in ("cast", "fill"):
            body.append(f"    {target}[...] = {operands[0]}")
        else:
            body.append(f"    np.{op}({', '.join(operands)}, {target})")
        ops += 1
    # stores: the last node of every written element, one fancy index per argument
    for a in arrays:
        stores = sorted(((index, n) for index, n in a.written.items() if n is not a.loads.get(index)), key=lambda item: item[0])
        if not stores:
            continue
        values = em.rows(em.buffer(stores[0][1]), [n.row for _, n in stores])
        indices = [index for index, _ in stores]
        if not indices[0]:
            body.append(f"    a{a.position}[...] = {values}{'' if em.flat else '[0]'}")
            continue
        columns = ", ".join(em.constant(np.array(col, dtype=np.intp), "i") for col in zip(*indices))
        body.append(f"    a{a.position}[{columns}{last}] = {values}")
    if isinstance(returned, Node):
        value = em.view(em.buffer(returned), f"{returned.row}:{returned.row + 1}")
        if returned.kind == "b":
            body.append(f"    return {value}.copy()" if em.flat else f"    return {value}[0].copy()")
        else:
            body.append(f"    return {value}[0]" if em.flat else f"    return {value}[0, 0]")
    elif returned is not None:
        body.append(f"    return {em.constant(returned)}")
    else:
        body.append("    return None")
    head = [f"def traced_{name}({', '.join(f'a{i}' for i in range(len(args)))}):"]
    space, source = em.build(body, head)
    function = space[f"traced_{name}"]
    function.operations = ops
    function.source = source
    function.written = tuple(a.position for a in arrays if any(n is not a.loads.get(i) for i, n in a.written.items()))
    return function, source


def _batch_size(arrays):
    """B: the last axis of an array read or written per run."""
    for a in arrays:
        for node in list(a.loads.values()) + list(a.written.values()):
            if node.kind == "b":
                return a.shape[-1]
    return 1


class TracedFunction:
    """A step function called through its traced programs, one per call signature (else the binding).

    Parameters
    ----------
    plain : callable
        The function bound to the numpy namespace (the fallback).
    function : function
        The step function itself.
    namespace_functions : iterable of function
        The step functions for the trace's binding.
    dtype : numpy float type
    programs : dict, optional
        (thread, signature) -> program (or None: not traceable); owned by the caller
        (e.g. ``CompiledModel.built``) so that runs of one case share it.
    """

    def __init__(self, plain, function, namespace_functions, dtype, programs=None):
        self.plain, self.function, self.functions, self.dtype = plain, function, tuple(namespace_functions), dtype
        self.programs = {} if programs is None else programs
        self.__name__ = function.__name__
        self.__doc__ = function.__doc__

    def program(self, args):
        """The traced program of a call with ``args`` (None: the binding is used)."""
        key = _signature(args)
        if key is None:
            return None
        key = (threading.get_ident(), key)  # a program's buffers are its own: one per thread
        if key not in self.programs:
            try:
                self.programs[key] = trace(self.function, self.functions, args, self.dtype)[0]
            except NotTraceable:
                self.programs[key] = None
        return self.programs[key]

    def __call__(self, *args):
        return self.specialize(*args)(*args)

    def specialize(self, *args):
        """The callable for calls like this one: its program, or the binding (not traceable, or aliased arguments).

        A caller that repeats calls with arguments of the same signature (the
        engine's loop: same static ints, shapes and dtypes, the written arrays
        the same objects) takes it once and saves the per-call checks.

        Parameters
        ----------
        *args
            A call's arguments.

        Returns
        -------
        callable
        """
        program = self.program(args)
        if program is None or _aliased(args, program.written):
            return self.plain
        return program


def _aliased(args, written):
    """Whether an array the program writes shares memory with another argument (the binding's order then matters)."""
    arrays = [(i, a) for i, a in enumerate(args) if isinstance(a, np.ndarray)]
    return any(np.may_share_memory(args[w], a) for w in written for i, a in arrays if i != w)
