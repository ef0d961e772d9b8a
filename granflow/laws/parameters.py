"""A law's kernel parameters as the continuum step loop passes them: one type for every law.

The loop holds each law's parameters as a ``float64[::1]`` array (the fields of the law's
``Parameters`` NamedTuple in order) and calls every kernel through a first-class function
pointer of the one type ``void(float64[::1], Cells)``, so it is compiled once for all laws.
The kernel itself is compiled for :class:`ParametersType` of its ``Parameters`` class: the
same machine representation as that array (numba's array data model), with ``p.name`` read
as the field's element. A law's kernel therefore keeps its named parameters (``p.gamma0``),
is compiled and cached once, in its own module's file, and its compiled code is called by the
loop directly (no adapter, no copy).

:class:`Packed` is the Python-side value of that type (a ``Parameters`` class and its array),
so that the compiled kernel the loop calls can also be called from Python (``check_kernel``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.datamodel import models, register_default
from numba.core.extending import (
    NativeValue,
    box,
    lower_getattr_generic,
    typeof_impl,
    unbox,
)
from numba.core.typing.templates import AttributeTemplate, infer_getattr

#: the type of the parameters at the pointer boundary (what the step loop holds)
ERASED = types.float64[::1]


class NoParameters(NamedTuple):
    """The parameters of a law whose kernel takes none."""


class ParametersType(types.Type):
    """``p`` inside a kernel: the fields of ``cls`` (a NamedTuple of floats) over an array.

    Its data model is the array's (:data:`ERASED`), so code compiled for it is called with
    that array by the step loop.
    """

    def __init__(self, cls):
        self.cls = cls
        self.fields = tuple(cls._fields)
        # what numba's array data model reads from the type
        self.dtype = types.float64
        self.ndim = 1
        self.layout = "C"
        super().__init__(
            name=f"Parameters[{cls.__module__}.{cls.__qualname__}({', '.join(self.fields)})]"
        )


@register_default(ParametersType)
class ParametersModel(models.ArrayModel):
    """The data model of :data:`ERASED` (so the machine types agree)."""


@infer_getattr
class _ParametersAttributes(AttributeTemplate):
    key = ParametersType

    def generic_resolve(self, typ, attr):
        if attr in typ.fields:
            return types.float64
        return None


@lower_getattr_generic(ParametersType)
def _parameter(context, builder, typ, value, attr):
    arr = context.make_array(ERASED)(context, builder, value=value)
    index = ir.Constant(ir.IntType(64), typ.fields.index(attr))
    return builder.load(cgutils.gep_inbounds(builder, arr.data, index))


class Packed:
    """A ``Parameters`` class with its values as an array (the Python value of
    :class:`ParametersType`)."""

    __slots__ = ("array", "cls")

    def __init__(self, cls, array):
        self.cls = cls
        self.array = np.ascontiguousarray(array, dtype=np.float64)
        if self.array.shape != (len(cls._fields),):
            raise ValueError(f"{len(cls._fields)} values for {cls.__name__}, not {array!r}")


@typeof_impl.register(Packed)
def _typeof_packed(val, c):
    return parameters_type(val.cls)


@unbox(ParametersType)
def _unbox_packed(typ, obj, c):
    arr = c.pyapi.object_getattr_string(obj, "array")
    native = c.unbox(ERASED, arr)
    c.pyapi.decref(arr)
    return NativeValue(native.value, is_error=native.is_error, cleanup=native.cleanup)


@box(ParametersType)
def _box_packed(typ, val, c):  # pragma: no cover - kernels return nothing
    return c.box(ERASED, val)


_TYPES: dict = {}


def parameters_type(cls) -> ParametersType:
    """The kernel-side type of the parameters ``cls`` (one instance per class)."""
    if cls not in _TYPES:
        _TYPES[cls] = ParametersType(cls)
    return _TYPES[cls]


def pack(params) -> Packed:
    """``params`` (a NamedTuple of floats, or ``()`` for none) as a :class:`Packed`."""
    if params == () and not hasattr(params, "_fields"):
        return Packed(NoParameters, np.zeros(0))
    fields = getattr(type(params), "_fields", None)
    if fields is None:
        raise TypeError(
            f"kernel parameters must be a typing.NamedTuple of floats, not {type(params).__name__}"
        )
    values = []
    for name, value in zip(fields, params, strict=True):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
            raise TypeError(
                f"kernel parameter {type(params).__name__}.{name} must be a float, not {value!r}"
            )
        values.append(float(value))
    return Packed(type(params), np.array(values, dtype=np.float64))
