"""`Launcher`: a data-oriented class's kernel launched without Taichi's per-call argument inspection.

Taichi's `Kernel.__call__` spends 50-120 us of Python on every launch on this machine (`swimopt bench lbm`,
`launch`): it builds the template key of every argument (for the owning object, a walk through its attribute
lookup), checks each value's type and sets it into a fresh launch context. A coupled step launches about 25
kernels per coarse step, with the same owner and template arguments every time, and the kernels themselves take
tens of microseconds on the small levels and the serial passes, so that inspection is a large part of the step
(docs/benchmarks.md).

`Launcher(owner, "name")` calls the kernel the ordinary way the first time for each combination of template
arguments (Taichi compiles and caches it), keeps the compiled kernel, and from then on only sets the scalar and
array arguments into a launch context and launches it: the same compiled code with the same arguments, so the
results are bit for bit those of the ordinary call. It covers what the solver's hot kernels take: `ti.i32` and
`ti.f32` scalars, `ti.template()` values that select a compiled variant (bools, ints) and C-contiguous numpy arrays
of the annotation's dtype; anything else (another array type or dtype, a kernel with a return value or a print)
goes through the ordinary call. Written against Taichi 1.7's kernel internals (the version pinned in
pyproject.toml); with any other version every call is the ordinary one.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import taichi as ti
from taichi.lang import impl
from taichi.types import ndarray_type, primitive_types, template

SUPPORTED_TAICHI = (1, 7)
_INT, _FLOAT, _ARRAY = 0, 1, 2
_NP_DTYPES = {id(ti.f32): np.dtype(np.float32), id(ti.i32): np.dtype(np.int32), id(ti.f64): np.dtype(np.float64)}


def _supported() -> bool:
    return tuple(ti.__version__[:2]) == SUPPORTED_TAICHI  # (major, minor, patch)


class Launcher:
    """`owner.<name>(*args)` for a kernel of a `ti.data_oriented` object, with a fast path after the first call of
    each variant (see the module docstring)."""

    def __init__(self, owner: Any, name: str):
        self._ordinary = getattr(owner, name)
        self._owner = owner
        wrapped = None
        for cls in type(owner).__mro__:
            if name in cls.__dict__:
                wrapped = cls.__dict__[name]
                break
        kernel = getattr(wrapped, "_primal", None)
        self._kernel = kernel
        self._cache: dict[tuple, Any] = {}
        self._fast = (_supported() and kernel is not None and kernel.return_type is None
                      and not getattr(kernel, "has_print", False))
        self._templates: list[int] = []
        self._args: list[tuple[int, int, Any]] = []  # (kind, position among the call's arguments, numpy dtype)
        if not self._fast:
            return
        for pos, argument in enumerate(kernel.arguments[1:]):  # [0] is the owner
            anno = argument.annotation
            if isinstance(anno, template):
                self._templates.append(pos)
            elif anno is ti.i32:
                self._args.append((_INT, pos, None))
            elif id(anno) in primitive_types.real_type_ids:
                self._args.append((_FLOAT, pos, None))
            elif (isinstance(anno, ndarray_type.NdarrayType) and anno.dtype is not None
                  and id(anno.dtype) in _NP_DTYPES and anno.ndim is not None):
                self._args.append((_ARRAY, pos, (_NP_DTYPES[id(anno.dtype)], anno.ndim)))
            else:
                self._fast = False
                return

    def __call__(self, *args: Any) -> None:
        if not self._fast:
            self._ordinary(*args)
            return
        key = tuple(args[pos] for pos in self._templates)
        compiled = self._cache.get(key)
        if compiled is None or not self._arrays_match(args):
            self._ordinary(*args)  # compiles this variant the ordinary way (and checks the arguments)
            if self._arrays_match(args):
                taichi_key = self._kernel.ensure_compiled(self._owner, *args)
                self._cache[key] = self._kernel.compiled_kernels[taichi_key]
            return
        ctx = compiled.make_launch_context()
        for slot, (kind, pos, _) in enumerate(self._args):
            value = args[pos]
            if kind == _INT:
                ctx.set_arg_int((slot,), int(value))
            elif kind == _FLOAT:
                ctx.set_arg_float((slot,), float(value))
            else:
                ctx.set_arg_external_array_with_shape((slot,), int(value.ctypes.data), value.nbytes, value.shape, 0)
        prog = impl.get_runtime().prog
        prog.launch_kernel(prog.compile_kernel(prog.config(), prog.get_device_caps(), compiled), ctx)

    def _arrays_match(self, args) -> bool:
        for kind, pos, spec in self._args:
            if kind == _ARRAY:
                value = args[pos]
                if not (isinstance(value, np.ndarray) and value.dtype == spec[0] and value.ndim == spec[1]
                        and value.flags.c_contiguous):
                    return False
        return True
