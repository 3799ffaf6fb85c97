"""The allowed list of an exercise: what of course_lib its cell may call.

An exercise cell names what it may use of course_lib in a line under its header::

    # EXERCISE ex06_2 [implement, 2 points]: write the function `pd_g_torque` ...
    # ALLOWED: dynamics.gravity_vector

While that cell and its check cells run, every callable of course_lib that the notebook's own code calls
raises :class:`NotAllowedError` unless the line names it: the functions of every course_lib module (each
module's dictionary holds a stand-in under every name the function has: ``course_lib.load_robot`` and
``course_lib.robot.load_robot`` are one object; numba kernels stay, and reading one gives its stand-in),
the methods, properties and ``__init__``/``__call__`` of every course_lib class (so a model or a
controller built in a given cell refuses too), the names the notebook imported before the guard went
on, and the modules the cell imports while it is on.  Nor may the notebook set or delete attributes of
course_lib's modules and objects (a model whose method it replaced would have the library call the
replacement).
Nothing has to be listed for a route to be closed: a function added to course_lib later is refused the
day it is added.  Naming a class (``robot.Robot``) allows all of it; naming a method or property
(``identification.BaseParameters.base_regressor``) allows that one.  A cell without the line may use
nothing of course_lib.

What stays open: numpy, scipy, sympy and the standard library; the robot's data (the attributes of a
robot and its links, and the properties of :class:`~course_lib.robot.Robot` and
:class:`~course_lib.robot.Link`); :mod:`course_lib.exercises`, whose ``check`` the check cells call.
Where a single call of another package answers an exercise, the cell refuses it with a second line,
``# NOT ALLOWED: scipy.spatial.transform.Rotation.as_euler`` (absolute names; a course_lib name there is
an error: it is refused already).

The library's own use of itself is never refused: a call is refused only when the first frame that is
the notebook's or course_lib's, walking out from the call, is the notebook's (:func:`_from_student`).
What the guard does not stop is in docs/grading.md (the static scan of the grader closes most of it).

Examples
--------
>>> guard_lists("# EXERCISE ex06_2 [implement, 2 points]: t\\n# ALLOWED: dynamics.gravity_vector\\n")
Lists(allowed=('dynamics.gravity_vector',), denied=())
"""

from __future__ import annotations

import functools
import importlib
import importlib.abc
import importlib.machinery
import inspect
import os
import re
import sys
import types
from dataclasses import dataclass

__all__ = ["Lists", "NotAllowedError", "guard_lists", "resolve_name", "qualified_name", "install_hooks", "OPEN_MODULES",
           "DATA_CLASSES", "DATA_METHODS"]

_ALLOWED_RE = re.compile(r"^[ \t]*#[ \t]*ALLOWED:[ \t]*(?P<names>.*?)[ \t]*$", re.M)
_DENIED_RE = re.compile(r"^[ \t]*#[ \t]*NOT ALLOWED:[ \t]*(?P<names>.*?)[ \t]*$", re.M)
#: Modules whose functions every exercise may call: the checks (and this guard, which refuses itself).
OPEN_MODULES = ("course_lib.exercises", "course_lib.guard")
#: Classes that are the robot's data, open in every exercise: their constructors, properties and the data
#: methods of :data:`DATA_METHODS` (their other methods, ``with_payload`` among them, are not).
DATA_CLASSES = ("course_lib.robot.Robot", "course_lib.robot.Link")
DATA_METHODS = ("__init__", "replace", "as_dict")
#: The special methods that are guarded (calling a class or an instance); the others (``__repr__``,
#: ``__eq__``, ``__getitem__``, ...) read data and stay open.
_GUARDED_DUNDERS = ("__init__", "__call__")
_ABSENT = object()


class NotAllowedError(RuntimeError):
    """A course_lib function that the current exercise's ALLOWED line does not name."""


@dataclass(frozen=True)
class Lists:
    """An exercise's guard: the course_lib names it allows, and the other packages' names it refuses."""

    allowed: tuple = ()
    denied: tuple = ()


def _names(line: str) -> tuple:
    return tuple(dict.fromkeys(n.strip() for n in line.split(",") if n.strip()))


def _in_course_lib(dotted: str) -> bool:
    """Is a name relative to course_lib (its first part one of course_lib's modules or names)?"""
    import importlib.util

    import course_lib

    first = dotted.split(".", 1)[0]
    return first.isidentifier() and (hasattr(course_lib, first)
                                     or importlib.util.find_spec("course_lib." + first) is not None)


def guard_lists(source: str) -> Lists:
    """The ``# ALLOWED:`` and ``# NOT ALLOWED:`` lines of an exercise cell (above its solution).

    ValueError for a line given twice, a course_lib name in ``NOT ALLOWED`` (refused already) or a name
    of another package in ``ALLOWED`` (open already)."""
    head = source.split("# BEGIN SOLUTION")[0]
    found = {}
    for what, rx in (("ALLOWED", _ALLOWED_RE), ("NOT ALLOWED", _DENIED_RE)):
        lines = rx.findall(head)
        if len(lines) > 1:
            raise ValueError(f"the cell has {len(lines)} '# {what}:' lines; write one")
        found[what] = _names(lines[0]) if lines else ()
    for name in found["ALLOWED"]:
        if name.startswith("@") or not _in_course_lib(name):
            raise ValueError(f"ALLOWED: {name} is not a name of course_lib (write module.function, for example "
                             "dynamics.gravity_vector; numpy, scipy and sympy are open anyway)")
    for name in found["NOT ALLOWED"]:
        if name.startswith("@") or _in_course_lib(name):
            raise ValueError(f"NOT ALLOWED: {name} is course_lib's, and every course_lib name that the ALLOWED "
                             "line does not name is refused already: drop it (NOT ALLOWED is for other "
                             "packages' calls, for example scipy.spatial.transform.Rotation.as_euler)")
    return Lists(found["ALLOWED"], found["NOT ALLOWED"])


def qualified_name(dotted: str) -> str:
    """A name as the student reads it: ``course_lib.dynamics.gravity_vector``, or an absolute one as is."""
    return "course_lib." + dotted if _in_course_lib(dotted) else dotted


def resolve_name(dotted: str):
    """The (owner, attribute, object) of a listed name, or None for a package that is not installed.

    ``dynamics.gravity_vector`` is relative to course_lib; a name whose first part is no course_lib module is
    absolute (``scipy.spatial.transform.Rotation.as_euler``).  An absolute name of a package that is not
    installed gives None (nothing to guard: the notebook cannot call it); a course_lib module whose optional
    dependency is not installed raises :class:`~course_lib.extras.MissingDependencyError` naming the package
    and its extra; any other name that does not resolve raises ValueError.
    """
    import importlib.util

    from .extras import missing_dependency

    relative = _in_course_lib(dotted)
    full = "course_lib." + dotted if relative else dotted
    parts = full.split(".")
    if not relative and importlib.util.find_spec(parts[0]) is None:
        return None
    for k in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError as exc:
            missing = missing_dependency(exc, ".".join(parts[:k]))
            if missing is not None:
                raise missing from None
            continue
        owner, rest = obj, parts[k:]
        try:
            for name in rest[:-1]:
                owner = getattr(owner, name)
            return owner, rest[-1], getattr(owner, rest[-1])
        except AttributeError:
            break
    raise ValueError(f"cannot find {full}")


def _from_student(depth: int = 2) -> bool:
    """Is the call ``depth`` frames up made by the notebook's own code rather than by the library?

    Walks outwards from the caller: the first frame that is the notebook's (``__main__``) means the
    student's call, the first that is course_lib's means the library's own use (allowed).  Frames of
    other packages (numpy's ``vectorize``, ``functools``, scipy's solvers calling a student's lambda) are
    walked through; a stack that ends without reaching course_lib (a worker thread) counts as the
    student's call too.
    """
    frame = sys._getframe(depth)
    while frame is not None:
        name = frame.f_globals.get("__name__") or ""
        if name == "__main__":
            return True
        module = sys.modules.get(name)
        # a library frame is one whose globals ARE a course_lib module's: a notebook that renames itself
        # (globals()["__name__"] = "course_lib.x") is still the notebook
        if (name == "course_lib" or name.startswith("course_lib.")) and \
                module is not None and getattr(module, "__dict__", None) is frame.f_globals:
            return False
        frame = frame.f_back
    return True


def _home(value) -> str | None:
    """The course_lib module a callable is defined in (None: not course_lib's, or an open module's)."""
    if isinstance(value, functools.partial):
        return _home(value.func)
    try:
        mod = value.__module__
    except Exception:  # noqa: BLE001 - an object whose attribute lookup raises is nobody's
        return None
    if not isinstance(mod, str) or not (mod == "course_lib" or mod.startswith("course_lib.")):
        return None
    return None if mod in OPEN_MODULES else mod


def _guardable(value) -> bool:
    """A module-level value that the guard stands in for: a course_lib function or other callable.  Not a
    class (its ``__init__`` and methods are guarded in the class, and it stays a class for ``isinstance``),
    nor an instance of a course_lib class (its class's ``__call__`` is guarded instead)."""
    if isinstance(value, (types.ModuleType, type)) or not callable(value):
        return False
    if _home(type(value)) is not None:
        return False
    return _home(value) is not None


def _course_modules() -> list:
    return [(n, m) for n, m in list(sys.modules.items())
            if isinstance(m, types.ModuleType) and (n == "course_lib" or n.startswith("course_lib."))
            and n not in OPEN_MODULES]


def _make_guard():
    """The guard's state and its two operations, in a closure (no module attribute a cell could empty)."""
    state = {"on": None, "message": ""}      # on: the exercise id while the guard is on
    blocked = {}                              # id(original) -> (original, stand-in) of module-level names
    patched = []                              # (owner, key, original, stand-in) to put back
    methods = {}                              # id(function of a guarded class) -> (function, stand-in)
    modules = []                              # (module, its class before) to put back
    failures = []                             # what could not be guarded (tests assert it stays empty)

    def swap(owner, key, original, new, failure: str | None = None) -> bool:
        """Put ``new`` at ``owner[key]`` (a dictionary) or ``owner.key``, recorded for :func:`allow` to put
        ``original`` back.  With ``failure`` (what is being guarded), an owner that refuses the attribute is
        recorded in ``failures`` and False returned; without it, the error is raised."""
        try:
            if isinstance(owner, dict):
                owner[key] = new
            else:
                setattr(owner, key, new)
        except (AttributeError, TypeError) as exc:
            if failure is None:
                raise
            failures.append(f"{failure}: {exc}")
            return False
        patched.append((owner, key, original, new))
        return True

    def stand_in(original, qualified: str):
        def blocked_call(*a, **k):
            if state["on"] is not None and _from_student():
                raise NotAllowedError(f"{qualified} {state['message']}")
            return original(*a, **k)

        for attr in ("__module__", "__name__", "__qualname__", "__doc__"):
            try:
                setattr(blocked_call, attr, getattr(original, attr))
            except (AttributeError, TypeError):
                pass
        return blocked_call

    class GuardedModule(types.ModuleType):
        """A course_lib module while the guard is on: reading a guarded name gives its stand-in."""

        def __getattribute__(self, name):
            value = super().__getattribute__(name)
            hit = blocked.get(id(value))
            return hit[1] if hit is not None and hit[0] is value else value

        def __setattr__(self, name, value):       # (the import system binds a submodule it loads: allowed)
            if state["on"] is not None and not isinstance(value, types.ModuleType) and _from_student():
                raise NotAllowedError(f"writing {self.__name__}.{name}: changing course_lib {state['message']}")
            super().__setattr__(name, value)

        def __delattr__(self, name):
            if state["on"] is not None and _from_student():
                raise NotAllowedError(f"deleting {self.__name__}.{name}: changing course_lib {state['message']}")
            super().__delattr__(name)

    def name_of(value, fallback: str) -> str:
        mod = _home(value) or ""
        qual = getattr(value, "__qualname__", None)
        return f"{mod}.{qual}" if mod and isinstance(qual, str) else fallback

    def guard_class(cls, exempt: set) -> None:
        if id(cls) in exempt:
            return
        data = f"{cls.__module__}.{cls.__qualname__}" in DATA_CLASSES
        if not data and not issubclass(cls, BaseException):
            guard_writes(cls)
        for key, raw in list(vars(cls).items()):
            if key.startswith("__") and key.endswith("__") and key not in _GUARDED_DUNDERS:
                continue
            if id(raw) in exempt or (data and key in DATA_METHODS):
                continue
            qual = f"{cls.__module__}.{cls.__qualname__}.{key}"
            new = None
            if isinstance(raw, property):
                if data:
                    continue
                new = property(*(stand_in(f, qual) if f is not None else None for f in (raw.fget, raw.fset, raw.fdel)),
                               raw.__doc__)
            elif isinstance(raw, functools.cached_property):
                new = functools.cached_property(stand_in(raw.func, qual))
                new.__set_name__(cls, key)
            elif isinstance(raw, staticmethod):
                if id(raw.__func__) in exempt:
                    continue
                new = staticmethod(stand_in(raw.__func__, qual))
            elif isinstance(raw, classmethod):
                if id(raw.__func__) in exempt:
                    continue
                new = classmethod(stand_in(raw.__func__, qual))
            elif inspect.isfunction(raw) or (callable(raw) and not isinstance(raw, type)):
                new = stand_in(raw, qual)
            if new is None or not swap(cls, key, raw, new, qual):
                continue
            func = getattr(raw, "__func__", raw)
            methods[id(func)] = (func, getattr(new, "__func__", new))

    def guard_writes(cls) -> None:
        """The notebook may not set or delete attributes of a course_lib object while the guard is on (a model
        whose method it replaced by a callable of its own would call that callable from the library)."""
        for key in ("__setattr__", "__delattr__"):
            write = stand_in(getattr(cls, key), f"{cls.__module__}.{cls.__qualname__}: changing a course_lib object")
            swap(cls, key, vars(cls).get(key, _ABSENT), write, f"{cls.__qualname__}.{key}")

    def guard_module(module, exempt: set) -> None:
        if type(module) is not types.ModuleType:          # a module with a class of its own is left to it
            if not isinstance(module, GuardedModule):
                failures.append(f"{module.__name__}: its class is {type(module).__name__}")
            return
        for key, value in list(vars(module).items()):
            if isinstance(value, type) and value.__module__ == module.__name__ and _home(value) is not None:
                guard_class(value, exempt)
            if id(value) in exempt or not _guardable(value):
                continue
            if id(value) not in blocked:
                blocked[id(value)] = (value, stand_in(value, name_of(value, f"{module.__name__}.{key}")))
            if not hasattr(value, "py_func"):   # a numba kernel stays in the dictionary, where the kernels that
                swap(vars(module), key, value, blocked[id(value)][1])          # call it find it when they compile
        modules.append((module, type(module)))
        module.__class__ = GuardedModule

    def guard_namespace(ns: dict) -> None:
        """Names the notebook imported before the guard went on (``from course_lib.dynamics import ...``)."""
        for key, value in list(ns.items()):
            new = None
            hit = blocked.get(id(value))
            if hit is not None and hit[0] is value:
                new = hit[1]
            elif isinstance(value, types.MethodType):          # g = model.gravity_vector, before the guard
                hit = methods.get(id(value.__func__))
                if hit is not None and hit[0] is value.__func__ and callable(hit[1]):
                    new = types.MethodType(hit[1], value.__self__)
            if new is not None:
                swap(ns, key, value, new)

    class Finder(importlib.abc.MetaPathFinder):
        """A course_lib module imported while the guard is on is guarded as soon as it has run."""

        def find_spec(self, name, path, target=None):
            if state["on"] is None or not name.startswith("course_lib.") or name in OPEN_MODULES:
                return None
            spec = importlib.machinery.PathFinder.find_spec(name, path, target)
            if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
                return spec
            loader = spec.loader

            class GuardingLoader(importlib.abc.Loader):
                def create_module(self, spec):
                    return loader.create_module(spec)

                def exec_module(self, module):
                    loader.exec_module(module)
                    if state["on"] is not None:
                        guard_module(module, state["exempt"])

                def __getattr__(self, attr):               # get_resource_reader, get_data, ...
                    return getattr(loader, attr)

            spec.loader = GuardingLoader()
            return spec

    finder = Finder()

    def forbid(exercise_id: str, allowed=(), denied=()) -> None:
        allow()
        exempt = set()
        for dotted in allowed:
            owner, attr, obj = resolve_name(dotted)
            exempt.add(id(obj))
            if isinstance(owner, type):
                exempt.add(id(vars(owner).get(attr)))
        listed = ", ".join(allowed) if allowed else "nothing of course_lib"
        state.update(on=exercise_id, exempt=exempt,
                     message=f"is not allowed in {exercise_id}, which allows {listed}: write this part yourself")
        for _, module in _course_modules():
            guard_module(module, exempt)
        codegen = sys.modules.get("course_lib.codegen")
        for module in (codegen.loaded_modules() if codegen is not None else ()):
            for key, value in list(vars(module).items()):     # a generated model's module: course_lib's too
                if inspect.isfunction(value) and not key.startswith("_"):
                    swap(vars(module), key, value,
                         stand_in(value, f"{module.__name__}.{key} (course_lib's generated dynamics)"))
        for dotted in denied:                             # another package's call that answers the exercise
            found = resolve_name(dotted)
            if found is None:
                continue
            owner, attr, original = found
            new = stand_in(original, dotted)
            places = [owner]
            home = sys.modules.get(getattr(original, "__module__", None) or "")
            if home is not None and not isinstance(owner, type):   # sympy.diffgeom.diffgeom beside sympy.diffgeom
                places.append(home)
            for place in dict.fromkeys(places):
                for key, value in list(vars(place).items()):
                    if value is original:
                        swap(place, key, value, new)
            blocked[id(original)] = (original, new)
        main = sys.modules.get("__main__")
        spaces = [vars(main)] if main is not None else []
        try:
            ip = get_ipython()  # noqa: F821 - defined in IPython kernels
        except NameError:
            ip = None
        if ip is not None and all(ip.user_ns is not s for s in spaces):
            spaces.append(ip.user_ns)
        for ns in spaces:
            guard_namespace(ns)
        if finder not in sys.meta_path:
            sys.meta_path.insert(0, finder)

    def allow() -> None:
        state.update(on=None, message="")
        while finder in sys.meta_path:
            sys.meta_path.remove(finder)
        while patched:
            owner, key, original, new = patched.pop()
            if isinstance(owner, dict):
                if owner.get(key) is new:                  # a name the cell rebound is the cell's
                    owner[key] = original
            elif vars(owner).get(key) is new:
                if original is _ABSENT:
                    delattr(owner, key)
                else:
                    setattr(owner, key, original)
        while modules:
            module, cls = modules.pop()
            if isinstance(module, GuardedModule):
                module.__class__ = cls
        blocked.clear()
        methods.clear()

    def active():
        return state["on"]

    return forbid, allow, active, failures


_forbid, _allow, _active, _FAILURES = _make_guard()


#: Exercise id -> its guard lists, as its exercise cell last ran in this kernel: what its check cells put back.
_CELL_GUARDS: dict = {}
_EXERCISE_LINE_RE = re.compile(r"#\s*EXERCISE (ex\d{2}_\d+)")
_CHECK_LINE_RE = re.compile(r"^# (?:CHECK|HIDDEN) (ex\d{2}_\d+)", re.M)


def _guard_cell(info) -> None:
    """IPython pre_run_cell hook: the guard is on while an exercise's cell runs, and while a check cell of an
    exercise whose cell has run in this kernel runs; any other cell runs without it.

    :func:`_guard_off` (post_run_cell) switches it off again after every cell, so nothing that runs between
    cells (a widget's callback, reached by a message from the browser) ever meets an exercise's guard."""
    _allow()
    src = getattr(info, "raw_cell", "") or ""
    m = _EXERCISE_LINE_RE.match(src.lstrip().split("\n", 1)[0])
    if m:
        exercise_id = m.group(1)
        _CELL_GUARDS.pop(exercise_id, None)
        try:
            _CELL_GUARDS[exercise_id] = guard_lists(src)
        except ValueError as exc:
            print(f"{exercise_id}: its ALLOWED line is not applied in this kernel: {exc}", file=sys.stderr)
            return
    else:
        m = _CHECK_LINE_RE.search(src)
        exercise_id = m.group(1) if m else None
    lists = _CELL_GUARDS.get(exercise_id)
    if lists is None:
        return
    try:
        _forbid(exercise_id, lists.allowed, lists.denied)
    except (ValueError, AttributeError, ImportError) as exc:
        _allow()
        print(f"{exercise_id}: its ALLOWED line is not applied in this kernel: {exc}", file=sys.stderr)


def _guard_off(result=None) -> None:
    """IPython post_run_cell hook: the guard off after every cell, however it ended."""
    _allow()


def install_hooks(ip=None) -> None:
    """Register :func:`_guard_cell` and :func:`_guard_off` with the running IPython (or ``ip``), once; not in a
    kernel the grader runs, where the grader sets the guard around each exercise's cells itself."""
    from .exercises import GRADING_ENV

    if ip is None:
        try:
            ip = get_ipython()  # noqa: F821
        except NameError:
            return
    if ip is None or os.environ.get(GRADING_ENV) == "1":
        return
    events = ip.events
    for event, hook in (("pre_run_cell", _guard_cell), ("post_run_cell", _guard_off)):
        if hook not in events.callbacks.get(event, []):
            events.register(event, hook)
