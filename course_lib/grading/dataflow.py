"""Which names a notebook cell binds and which it reads from the cells before it (its data flow).

The grader skips the given cells tagged ``demo`` (a plot, a viewer, a thesis figure that no grade depends
on) unless a cell that runs reads a name whose latest binding before it is in such a cell: then it
runs them all (:func:`course_lib.grading.notebook.rebuild`).  This module answers "reads from before"
statically, for the notebook's top level:

* a cell *binds* the names it assigns, imports, defines (``def``, ``class``) or declares ``global``
  and assigns in a function;
* a cell *reads from before* a name it uses before binding it itself: a top-level use that no earlier,
  unconditional top-level statement of the cell bound (``x = 1; y = x`` does not read ``x`` from
  before; ``y = x; x = 1`` does), any global a function, lambda, class body or generator expression of
  the cell uses (those run later, when any cell may have rebound the name), and ``globals().get("x")``
  or ``globals()["x"]`` with a literal name.

A cell whose names cannot be followed statically (a syntax error or IPython magic, ``from m import *``,
``eval``/``exec``/``vars``/``locals``/``dir``/``globals()`` used otherwise, the output history ``_``,
``_3``, ``Out``, ``get_ipython``, a ``__dict__`` or ``__globals__``) gives ``None``: the caller then
assumes it may read anything.  Mutation is not followed (``robot.links.append(x)`` binds nothing):
the grader checks instead, in every trusted run, that each check of the reference answers as its key
says, so a demo cell on which a check depends is found there.

>>> [sorted(s) for s in cell_names("import numpy as np\\nq = np.zeros(3)\\nprint(q + offset)")]
[['np', 'q'], ['offset', 'print']]
>>> sorted(cell_names("def f(x):\\n    return x + gain\\ngain = 2.0")[1])
['gain']
>>> cell_names("%timeit f()") is None
True
"""
from __future__ import annotations

import ast
import functools
import re
import symtable

__all__ = ["cell_names", "reads_from"]

#: Names whose use means a cell may read or bind any name.
_DYNAMIC_NAMES = frozenset({"eval", "exec", "vars", "locals", "dir", "compile", "__import__", "get_ipython",
                            "__builtins__", "__builtin__", "builtins", "breakpoint", "In", "Out", "_", "__", "___",
                            "_i", "_ii", "_iii", "_oh", "_ih", "_dh"})
_DYNAMIC_ATTRS = frozenset({"user_ns", "__dict__", "f_globals", "f_locals", "f_back", "__globals__", "modules"})
_HISTORY = re.compile(r"_i*\d+$")
_DEFERRED = ("function", "class")      # symtable scope types whose body runs later (lambda and genexpr are "function")


def _literal_globals(nodes) -> tuple[set, set]:
    """(ids of the ``globals`` Name nodes used as globals().get("x") or globals()["x"], the names x)."""
    ok, names = set(), set()
    for node in nodes:
        call = key = None
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" \
                and node.args:
            call, key = node.func.value, node.args[0]
        elif isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Load):
            call, key = node.value, node.slice
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id == "globals" \
                and not call.args and not call.keywords and isinstance(key, ast.Constant) \
                and isinstance(key.value, str):
            ok.add(id(call.func))
            names.add(key.value)
    return ok, names


def _scope_globals(table) -> tuple[set, set]:
    """(global names the nested scopes of ``table`` use, those of them assigned there via ``global``)."""
    used, assigned = set(), set()
    for child in table.get_children():
        for s in child.get_symbols():
            if s.is_global() and (s.is_referenced() or s.is_assigned()):
                used.add(s.get_name())
                if s.is_declared_global() and s.is_assigned():
                    assigned.add(s.get_name())
        u, a = _scope_globals(child)
        used |= u
        assigned |= a
    return used, assigned


def _deferred_globals(table) -> set:
    """Globals used by the scopes of ``table`` whose code runs later (functions, lambdas, classes, generators):
    such a scope's own globals and those of every scope inside it; inside a comprehension, its deferred ones."""
    out = set()
    for child in table.get_children():
        if child.get_type() in _DEFERRED and not child.get_name().endswith("comp"):
            out |= {s.get_name() for s in child.get_symbols() if s.is_global() and s.is_referenced()}
            out |= _scope_globals(child)[0]
        else:
            out |= _deferred_globals(child)
    return out


def _names_in(node) -> set:
    """Every name a piece of code mentions: used, assigned, imported or defined."""
    out = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Name):
            out.add(n.id)
        elif isinstance(n, (ast.Import, ast.ImportFrom)):
            out |= {a.asname or a.name.split(".")[0] for a in n.names}
        elif isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(n.name)
    return out


def _bound_first(stmt) -> set:
    """Names a top-level statement binds before it reads them (so a later use in the cell is its own)."""
    out = set()
    if isinstance(stmt, (ast.Import, ast.ImportFrom)):
        out = {a.asname or a.name.split(".")[0] for a in stmt.names}
    elif isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        out = {stmt.name}
    elif isinstance(stmt, (ast.Assign, ast.AnnAssign)) and stmt.value is not None:
        targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
        plain = set()
        for t in targets:
            for sub in ast.walk(t):
                if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                    plain.add(sub.id)
        out = plain - _names_in(stmt.value)
    return out


#: Cells up to this many characters are analysed once per process (the given cells are the same in every
#: rebuild of a notebook, for every student); a longer cell (a student's, say) is analysed each time.
CACHED_CHARS = 20_000


def cell_names(source: str):
    """``(binds, reads_from_before)`` of one code cell as frozensets, or ``None`` when its names cannot
    be followed statically (see the module's text), including a cell too deeply nested to analyse."""
    return _cached_names(source) if len(source) <= CACHED_CHARS else _names_or_none(source)


def _names_or_none(source: str):
    try:
        return _cell_names(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError, TypeError):
        return None


_cached_names = functools.lru_cache(maxsize=4096)(_names_or_none)


def _cell_names(source: str):
    tree = ast.parse(source)
    table = symtable.symtable(source, "<cell>", "exec")
    nodes = list(ast.walk(tree))
    ok_globals, literal_reads = _literal_globals(nodes)
    stored = {n.id for n in nodes if isinstance(n, ast.Name) and not isinstance(n.ctx, ast.Load)}
    for node in nodes:
        if isinstance(node, ast.Name):
            if node.id == "globals" and id(node) not in ok_globals:
                return None
            if (node.id in _DYNAMIC_NAMES or _HISTORY.match(node.id)) and node.id not in stored:
                return None
        elif isinstance(node, ast.Attribute) and node.attr in _DYNAMIC_ATTRS:
            return None
        elif isinstance(node, ast.ImportFrom) and any(a.name == "*" for a in node.names):
            return None
        elif isinstance(node, ast.Constant) and node.value == "__main__":
            return None
    top = {s.get_name(): s for s in table.get_symbols()}
    nested_used, nested_assigned = _scope_globals(table)
    binds = {n for n, s in top.items() if s.is_assigned() or s.is_imported() or s.is_namespace()} | nested_assigned
    binds.discard("globals")
    candidates = ({n for n, s in top.items() if s.is_referenced()} | nested_used) - {"globals"}
    # in order: a name is the cell's own once an unconditional top-level statement has bound it first
    own, settled = set(), set()
    for stmt in tree.body:
        first = _bound_first(stmt)
        for name in _names_in(stmt) & candidates - settled:
            settled.add(name)
            if name in first:
                own.add(name)
    reads = (candidates - own) | _deferred_globals(table) | literal_reads
    return frozenset(binds), frozenset(reads)


def reads_from(names: list) -> list[dict]:
    """For each cell ``k`` (``names[k]`` as :func:`cell_names` gives it), ``{name: j}``: the names it reads
    from before and the latest earlier cell ``j`` that binds each (names no earlier cell binds left out).
    A cell that cannot be followed (``None``) reads nothing here: the caller decides what that means."""
    last: dict = {}
    out = []
    for k, entry in enumerate(names):
        if entry is None:
            out.append({})
            continue
        binds, reads = entry
        out.append({n: last[n] for n in reads if n in last})
        for n in binds:
            last[n] = k
    return out
