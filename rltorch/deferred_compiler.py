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
_allowed: list = []  # allow_in_graph(fn) calls made before Dynamo loaded
_disabled: weakref.WeakSet = weakref.WeakSet()  # deferred disable wrappers to resolve at load
_torch_broadcast_shapes = None  # torch's own, once ours stood in for it
_executing = threading.RLock()  # one thread executes the real module; the others wait for it
_executor: int | None = None  # that thread, while it runs the module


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
    """``torch._dynamo`` before it has executed; any missing attribute executes it."""

    def __getattr__(self, name: str):
        if (
            name.startswith("__") and name.endswith("__") and name != "__all__"
        ) or _executor == threading.get_ident():
            raise AttributeError(name)  # the executing thread sees a partly run module, as in any import
        return getattr(_execute(self), name)


def _execute(module: types.ModuleType) -> types.ModuleType:
    """Runs the real ``torch._dynamo`` into ``module``; then the remembered registrations."""
    with _executing:
        return _execute_locked(module)


def _execute_locked(module: types.ModuleType) -> types.ModuleType:
    global _executor
    if not isinstance(module, _DeferredModule) or _executor is not None:  # done, or this thread is running it
        return module
    for name, value in DEFERRED.items():
        if module.__dict__.get(name) is value:
            del module.__dict__[name]
    _use_own_broadcast_shapes(False)
    _executor = threading.get_ident()
    try:
        module.__spec__.loader.exec_module(module)
    finally:
        _executor = None
    module.__class__ = types.ModuleType  # only now: another thread's lookup waits on the lock until here
    for fn in _allowed:
        module.allow_in_graph(fn)
    _allowed.clear()
    for wrapper in list(_disabled):
        wrapper.resolve()
    return module


class _Existing(importlib.abc.Loader):
    """A submodule that executing ``torch._dynamo`` already imported: that module, not a second copy."""

    def __init__(self, module: types.ModuleType):
        self.module, self.spec = module, module.__spec__

    def create_module(self, spec):
        return self.module

    def exec_module(self, module):
        module.__spec__ = self.spec


class _DeferLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self.loader = loader

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        module.__spec__.loader = module.__loader__ = self.loader
        module.__dict__.update(DEFERRED)
        module.__class__ = _DeferredModule
        _use_own_broadcast_shapes(True)


class DynamoFinder(importlib.abc.MetaPathFinder):
    """First on ``sys.meta_path``: defers ``torch._dynamo``; executes it before a submodule import."""

    def find_spec(self, name, path=None, target=None):
        if name == NAME:
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            if spec is None or spec.loader is None:
                return None
            spec.loader = _DeferLoader(spec.loader)
            return spec
        if name.startswith(NAME + "."):
            parent = sys.modules.get(NAME)
            if isinstance(parent, _DeferredModule) and _executor != threading.get_ident():
                _execute(parent)
                if name in sys.modules:
                    return importlib.machinery.ModuleSpec(name, _Existing(sys.modules[name]))
        return None


def install() -> bool:
    """Defers ``torch._dynamo`` unless it is loaded already or ``RLTORCH_EAGER_DYNAMO=1``."""
    if os.environ.get(OPT_OUT, "") not in ("", "0") or NAME in sys.modules:
        return False
    if not any(isinstance(finder, DynamoFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, DynamoFinder())
    return True
