"""numba's decorators, deferred until a kernel is first needed, so that importing the model costs no numba.

A mass run on the paper's path calls only the kernels compiled ahead of time (world/aot_kernels.py)
and would otherwise pay ~0.4 s of CPU importing numba for kernels it never calls. Before numba is
imported, ``njit`` and ``intrinsic`` return stand-ins, ``overload`` records its registration, and
``types``, ``cgutils``, ``leading_zeros`` and llvmlite's ``ir`` are stand-ins, as is a ``deferred`` value. The first use of any stand-in
(a call, an attribute such as ``signatures``, or numba typing it) imports numba, makes every real
object, puts it in place of its stand-in in every loaded module's namespace (so kernels compile
against real dispatchers, as numba requires for calls and inlining), and runs the recorded
registrations. A kernel's stand-in held elsewhere (a tuple, a closure) keeps working: it forwards
to its dispatcher, numba types it as that dispatcher, and it pickles by name; intrinsics and numba's
modules must be module globals, as they are here. The first use is atomic: other threads wait until
every object is real, and a failure leaves nothing half made (the next use tries again). Once numba
is in, these are numba's own decorators.
The dispatchers are the ones ``numba.njit`` makes from the same functions, so the on-disk cache
(``cache=True``) and the compiled code are unchanged.

>>> @njit(cache=False)
... def twice(x):
...     return 2 * x
>>> twice(21), twice.py_func(21)
(42, 42)
"""

from __future__ import annotations

import importlib
import inspect
import sys
import threading
from collections.abc import Callable
from typing import Any

_LOCK = threading.RLock()
_numba: Any = None  # the numba module once materialise() ran
_READY = False  # every stand-in made, placed and registered (set last, under _LOCK)
_STAND_INS: list[_StandIn] = []
_REGISTRATIONS: list[tuple[Any, dict, Callable]] = []  # overload(target, **options)(impl), not yet run


class _StandIn:
    """What a numba object is before numba is imported: ``_make()`` makes it."""

    def __init__(self) -> None:
        self._real: Any = None
        with _LOCK:
            _STAND_INS.append(self)

    def _make(self) -> Any:
        raise NotImplementedError

    def _get(self) -> Any:
        if not _READY:
            materialise()
        if self._real is None:  # asked for while materialise() makes the others (this thread holds _LOCK)
            self._real = self._make()
        return self._real

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "_real":  # copy, pickle and hasattr probes: not numba's
            raise AttributeError(name)
        return getattr(self._get(), name)

    @property
    def _numba_type_(self) -> Any:  # numba's generic typeof looks for it on any value
        return self._get()._numba_type_


class Kernel(_StandIn):
    """``njit(**options)(py_func)`` before numba: calls and attributes go to the dispatcher."""

    def __init__(self, py_func: Callable, options: dict) -> None:
        super().__init__()
        self.py_func = self.__wrapped__ = py_func
        self.__name__, self.__qualname__ = py_func.__name__, py_func.__qualname__
        self.__module__, self.__doc__ = py_func.__module__, py_func.__doc__
        self._options = options

    def _make(self) -> Any:
        return _numba.njit(**self._options)(self.py_func)

    def __call__(self, *args, **kwargs):
        return self._get()(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<kernel {self.__qualname__} (numba not imported yet)>" if self._real is None else repr(self._real)

    def __reduce__(self):  # by name, as numba's dispatchers pickle: the module's kernel at load
        return _by_name, (self.__module__, self.__qualname__)


def _by_name(module: str, qualname: str) -> Any:
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


class _Intrinsic(Kernel):
    def _make(self) -> Any:
        from numba.extending import intrinsic as numba_intrinsic

        return numba_intrinsic(**self._options)(self.py_func) if self._options else numba_intrinsic(self.py_func)


class _Attr(_StandIn):
    """A module of numba's (``name`` None) or one of its attributes."""

    def __init__(self, module: str, name: str | None = None) -> None:
        super().__init__()
        self._where = module, name

    def _make(self) -> Any:
        mod = importlib.import_module(self._where[0])
        return mod if self._where[1] is None else getattr(mod, self._where[1])


class _Value(_StandIn):
    """A value built from numba's or llvmlite's objects (an LLVM type, say), made with the rest."""

    def __init__(self, make: Callable[[], Any]) -> None:
        super().__init__()
        self._make = make


def deferred(make: Callable[[], Any]) -> Any:
    """``make()``, computed when numba is imported (a module's constant of llvmlite's types)."""
    return make() if _READY else _Value(make)


def _decorator(cls: type[Kernel], eager: Callable[[], Callable]) -> Callable:
    def decorate(*args, **options):
        if args and not (len(args) == 1 and inspect.isfunction(args[0])):
            materialise()  # an eager signature: numba compiles at decoration, so numba now
        with _LOCK:  # a stand-in made while another thread materialises would miss its turn
            if not _READY:
                if args:  # @njit, or njit(py_func, **options)
                    return cls(args[0], options)
                return lambda py_func: decorate(py_func, **options)
        return eager()(*args, **options)

    return decorate


njit = _decorator(Kernel, lambda: _numba.njit)
intrinsic = _decorator(_Intrinsic, lambda: importlib.import_module("numba.extending").intrinsic)


def overload(target: Any, **options) -> Callable:
    """numba.extending.overload, registered when numba is imported (it returns ``impl`` itself)."""
    def register(impl: Callable) -> Callable:
        with _LOCK:
            if not _READY:
                _REGISTRATIONS.append((target, options, impl))
                return impl
        return importlib.import_module("numba.extending").overload(target, **options)(impl)

    return register


types = _Attr("numba.core.types")
cgutils = _Attr("numba.core.cgutils")
leading_zeros = _Attr("numba.cpython.unsafe.numbers", "leading_zeros")
ir = _Attr("llvmlite.ir")


def materialise() -> None:
    """Import numba and put the real objects in place of the stand-ins (once; later calls do nothing)."""
    global _numba, _READY
    with _LOCK:
        if _READY or _numba is not None:  # done, or under way in this thread (a _make asked for numba)
            return
        import numba
        from numba.core.typing.typeof import typeof_impl
        from numba.extending import overload as numba_overload

        _numba = numba
        try:
            for s in _STAND_INS:
                if s._real is None:
                    s._real = s._make()
            while _REGISTRATIONS:  # one at a time: a retry after a failure registers none twice
                target, options, impl = _REGISTRATIONS[0]
                numba_overload(target, **options)(impl)
                _REGISTRATIONS.pop(0)
        except BaseException:
            for s in _STAND_INS:
                s._real = None
            _numba = None
            raise
        for mod in list(sys.modules.values()):
            _replace_in(getattr(mod, "__dict__", None))
        typeof_impl.register(_StandIn)(lambda val, c: typeof_impl(val._get(), c))  # a singledispatch: every kind
        _READY = True


def _replace_in(namespace: dict | None) -> None:
    if not isinstance(namespace, dict):
        return
    for name, value in list(namespace.items()):
        if isinstance(value, _StandIn) and value._real is not None:
            namespace[name] = value._real


def loaded() -> bool:
    """Whether numba has been imported for the kernels (for tests and diagnostics)."""
    return _READY
