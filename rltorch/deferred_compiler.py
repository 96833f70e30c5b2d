"""torch's compiler stack (``torch._dynamo``, symbolic shapes and SymPy) loaded when something
compiles, not when tensordict and TorchRL are imported or a tensordict is indexed.

An eager run never compiles, yet it pays for the compiler twice on a 2-core machine:

- ``torch._dynamo``, 1.3-1.5 s: ``import tensordict`` and ``import torchrl`` mark functions for the
  compiler at import time (``torch.compiler.allow_in_graph``, ``assume_constant_result``,
  ``disable``), torch's optimizers wrap their methods in ``torch._disable_dynamo`` and call
  ``torch._dynamo.graph_break()`` in every ``step``, and TorchRL's collector checks its policy
  against ``torch._dynamo.eval_frame.OptimizedModule``;
- ``torch.fx.experimental.symbolic_shapes`` with SymPy, 0.7 s: ``torch.broadcast_shapes``
  imports them on its first call, which tensordict's indexing and TorchRL's spec checks make.

:func:`install` (called by ``import rltorch``) puts :class:`DynamoFinder` first on
``sys.meta_path``. When ``torch._dynamo`` is first imported, the module object is created from
its real spec but not executed; it holds deferred forms of the names these libraries use in
eager code:

- ``assume_constant_result(fn)``: sets ``fn._dynamo_marked_constant``, as Dynamo's own does;
- ``allow_in_graph(fn)``: remembered, registered with Dynamo when it loads;
- ``disable(fn, ...)``: a wrapper that calls ``fn`` while Dynamo is not loaded (nothing can be
  compiling then) and the real ``torch._dynamo.disable(fn, ...)`` once it is (resolved at load);
- ``is_compiling()``: ``torch.compiler.is_compiling()``; ``graph_break()``: nothing, as outside
  a trace.

Any other attribute (``torch.compile``, ``torch._dynamo.config``, a submodule import) executes the
real module into that same object, which overwrites these names with Dynamo's own, so there is
one ``torch._dynamo`` module throughout. At the same time ``torch.broadcast_shapes`` gets a
plain-integer path (:func:`broadcast_shapes`; any other input, a trace, or Dynamo loaded: torch's
own), so SymPy stays unloaded too. ``tests/test_deferred_compiler.py`` checks that an eager run
loads neither and that compiled code gives the same results. ``RLTORCH_EAGER_DYNAMO=1`` turns
both off.

The same finder defers two libraries that TorchRL imports at start-up for features a run may not
use (:data:`LIBRARIES`): ``mujoco`` (with ``glfw``, 0.2-0.3 s: ``torchrl.envs.custom``'s MuJoCo
envs) and ``ray`` (0.4-0.7 s where it is installed: ``torchrl.data``'s Ray buffer). Each is created
from its real spec with nothing run; the attributes the import system sets (``__file__``,
``__path__``, ``__spec__``) answer without running it, and any other attribute (``__version__``
included) or a submodule import runs the real module into that same object. A Fetch env or ``collector.backend=ray`` therefore loads them when it is
built. ``RLTORCH_EAGER_IMPORTS=1`` imports them eagerly.
"""

from __future__ import annotations

import functools
import importlib.abc
import importlib.machinery
import os
import sys
import threading
import types
import weakref

NAME = "torch._dynamo"
OPT_OUT = "RLTORCH_EAGER_DYNAMO"
LIBRARIES = ("mujoco", "ray")  # deferred with no names of their own: any attribute runs them
LIBRARIES_OPT_OUT = "RLTORCH_EAGER_IMPORTS"
_allowed: list = []  # allow_in_graph(fn) calls made before Dynamo loaded
_disabled: weakref.WeakSet = weakref.WeakSet()  # deferred disable wrappers to resolve at load
_torch_broadcast_shapes = None  # torch's own, once ours stood in for it
_executing = threading.RLock()  # one thread executes a real module; the others wait for it
_executors: dict[str, int] = {}  # module name -> the thread running it, while it runs
_deferred: set[str] = set()  # the module names the finder defers


def loaded() -> bool:
    """True once the real ``torch._dynamo`` has executed (or was never deferred)."""
    module = sys.modules.get(NAME)
    return module is not None and not isinstance(module, _DeferredModule)


def _assume_constant_result(fn):
    fn._dynamo_marked_constant = True
    return fn


def _allow_in_graph(fn):
    _allowed.append(fn)
    return fn


def _is_compiling() -> bool:
    import torch.compiler

    return torch.compiler.is_compiling()


def _graph_break(msg: str = "") -> None:
    """A no-op outside a trace, like Dynamo's."""


class _Deferred:
    """``torch._dynamo.disable(fn, ...)`` made when Dynamo is needed: ``fn`` itself until then."""

    def __init__(self, fn, args: tuple, kwargs: dict):
        functools.update_wrapper(self, fn)
        self.fn, self.args, self.kwargs, self.real = fn, args, kwargs, None

    def resolve(self):
        if self.real is None:
            self.real = sys.modules[NAME].disable(self.fn, *self.args, **self.kwargs)
        return self.real

    def __call__(self, *args, **kwargs):
        if self.real is not None:
            return self.real(*args, **kwargs)
        if not loaded():
            return self.fn(*args, **kwargs)
        return self.resolve()(*args, **kwargs)

    def __get__(self, instance, owner=None):
        return self if instance is None else types.MethodType(self, instance)


def _disable(fn=None, *args, **kwargs):
    if fn is None:
        return lambda function: _disable(function, *args, **kwargs)
    wrapper = _Deferred(fn, args, kwargs)
    _disabled.add(wrapper)
    return wrapper


DEFERRED = {
    "assume_constant_result": _assume_constant_result,
    "allow_in_graph": _allow_in_graph,
    "disable": _disable,
    "is_compiling": _is_compiling,
    "graph_break": _graph_break,
}


def broadcast_ints(shapes) -> list[int] | None:
    """The broadcast of shapes of non-negative Python ints (NumPy's rule: right-aligned, each size
    equal or 1; an int is a 1-d shape, None is skipped); None for anything else or a mismatch."""
    common: list[int] = []
    for shape in shapes:
        if shape is None:
            continue
        if type(shape) is int:
            shape = (shape,)
        elif not isinstance(shape, tuple | list):
            return None
        if len(shape) > len(common):
            common[:0] = [1] * (len(shape) - len(common))
        for index in range(-len(shape), 0):
            size, current = shape[index], common[index]
            if type(size) is not int or size < 0:
                return None
            if size == current or size == 1:
                continue
            if current != 1:
                return None
            common[index] = size
    return common


def broadcast_shapes(*shapes):
    """``torch.broadcast_shapes`` by :func:`broadcast_ints` where it answers, else torch's own (its
    result or its error); torch's own while tracing or once Dynamo is loaded."""
    import torch

    if loaded() or torch.jit.is_tracing():
        return _torch_broadcast_shapes(*shapes)
    common = broadcast_ints(shapes)
    return _torch_broadcast_shapes(*shapes) if common is None else torch.Size(common)


def _use_own_broadcast_shapes(on: bool) -> None:
    global _torch_broadcast_shapes
    import torch
    import torch.functional

    if _torch_broadcast_shapes is None:
        if not on:
            return
        _torch_broadcast_shapes = torch.functional.broadcast_shapes
    torch.broadcast_shapes = torch.functional.broadcast_shapes = (
        broadcast_shapes if on else _torch_broadcast_shapes
    )


class _DeferredModule(types.ModuleType):
    """A deferred module before it has executed; any missing attribute executes it."""

    def __getattr__(self, name: str):
        probe = self.__name__ == NAME and name.startswith("__") and name.endswith("__") and name != "__all__"
        if probe or _executors.get(self.__name__) == threading.get_ident():
            raise AttributeError(name)  # the executing thread sees a partly run module, as in any import
        return getattr(_execute(self), name)


def _execute(module: types.ModuleType) -> types.ModuleType:
    """Runs the real module into ``module``; for ``torch._dynamo``, then the remembered registrations."""
    with _executing:
        return _execute_locked(module)


def _execute_locked(module: types.ModuleType) -> types.ModuleType:
    name = module.__name__
    if not isinstance(module, _DeferredModule) or name in _executors:  # done, or this thread is running it
        return module
    dynamo = name == NAME
    if dynamo:
        for key, value in DEFERRED.items():
            if module.__dict__.get(key) is value:
                del module.__dict__[key]
        _use_own_broadcast_shapes(False)
    _executors[name] = threading.get_ident()
    try:
        module.__spec__.loader.exec_module(module)
    finally:
        del _executors[name]
    module.__class__ = types.ModuleType  # only now: another thread's lookup waits on the lock until here
    if dynamo:
        for fn in _allowed:
            module.allow_in_graph(fn)
        _allowed.clear()
        for wrapper in list(_disabled):
            wrapper.resolve()
    return module


class _AfterParent(importlib.abc.Loader):
    """A submodule of a deferred package: the package executes first, when the submodule is imported
    (not when its spec is only looked up, as ``importlib.util.find_spec`` does); if that imported the
    submodule already, the import gives that module, not a second copy."""

    def __init__(self, parent: types.ModuleType, loader):
        self.parent, self.loader = parent, loader
        self.existing = self.existing_spec = None  # a submodule the parent's execution imported, and its spec

    def create_module(self, spec):
        _execute(self.parent)
        self.existing = sys.modules.get(spec.name)
        if self.existing is None:
            return self.loader.create_module(spec)
        self.existing_spec = self.existing.__spec__
        return self.existing

    def exec_module(self, module):
        if module is self.existing:
            if module.__spec__ is not self.existing_spec:  # the import system set this lookup's spec
                module.__spec__ = self.existing_spec
            return
        module.__spec__.loader = module.__loader__ = self.loader
        self.loader.exec_module(module)


class _DeferLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self.loader = loader

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        module.__spec__.loader = module.__loader__ = self.loader
        module.__class__ = _DeferredModule
        if module.__name__ == NAME:
            module.__dict__.update(DEFERRED)
            _use_own_broadcast_shapes(True)


class DynamoFinder(importlib.abc.MetaPathFinder):
    """First on ``sys.meta_path``: defers ``torch._dynamo`` and :data:`LIBRARIES`; executes a deferred
    package before a submodule import."""

    def find_spec(self, name, path=None, target=None):
        if name in _deferred:
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            if spec is None or spec.loader is None:
                return None
            spec.loader = _DeferLoader(spec.loader)
            return spec
        parent = sys.modules.get(name.rpartition(".")[0])
        if isinstance(parent, _DeferredModule) and _executors.get(parent.__name__) != threading.get_ident():
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            if spec is None or spec.loader is None:
                return spec
            spec.loader = _AfterParent(parent, spec.loader)
            return spec
        return None


def install() -> bool:
    """Defers ``torch._dynamo`` unless it is loaded already or ``RLTORCH_EAGER_DYNAMO=1``, and each of
    :data:`LIBRARIES` not loaded yet unless ``RLTORCH_EAGER_IMPORTS=1``; True if it defers any."""
    if os.environ.get(OPT_OUT, "") in ("", "0") and NAME not in sys.modules:
        _deferred.add(NAME)
    if os.environ.get(LIBRARIES_OPT_OUT, "") in ("", "0"):
        _deferred.update(name for name in LIBRARIES if name not in sys.modules)
    if not _deferred:
        return False
    if not any(isinstance(finder, DynamoFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, DynamoFinder())
    return True


def deferred(name: str) -> bool:
    """True while ``name`` is a deferred module that has not executed."""
    return isinstance(sys.modules.get(name), _DeferredModule)
