"""Common machinery of the laws: build from a scene table, validate, round-trip."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import attrs

from granflow.errors import SceneError, UnknownKeyError


def positive(inst, attribute, value):
    """attrs validator: a finite number > 0."""
    _number(attribute, value)
    if not value > 0:
        raise ValueError(f"a number > 0|{value!r}")


def non_negative(inst, attribute, value):
    """attrs validator: a finite number >= 0."""
    _number(attribute, value)
    if not value >= 0:
        raise ValueError(f"a number >= 0|{value!r}")


def auto_or(check, expected: str):
    """attrs validator: ``"auto"``, or a value the validator ``check`` accepts. Any other value
    is refused naming ``expected`` (what the key takes beside ``"auto"``) and the value given:
    ``auto_or(positive, "a fraction in (0, 1]")``."""

    def validate(inst, attribute, value):
        if value == "auto":
            return
        try:
            check(inst, attribute, value)
        except ValueError:
            raise ValueError(f'{expected} or "auto"|{value!r}') from None

    return validate


def unit_interval(inst, attribute, value):
    """attrs validator: a number in the open interval (0, 1)."""
    _number(attribute, value)
    if not 0 < value < 1:
        raise ValueError(f"a number in (0, 1)|{value!r}")


def finite(inst, attribute, value):
    """attrs validator: a finite number."""
    _number(attribute, value)


def _number(attribute, value):
    import math

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"a finite number|{value!r}")


@attrs.frozen
class Law:
    """Base of every law: the attrs fields are the law's scene parameters.

    Subclasses set ``name`` (the registered name, filled in by the registry when built from
    an entry point) and may override :meth:`validate` for checks across fields.
    """

    name: ClassVar[str] = ""

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        return tuple(f.alias for f in attrs.fields(cls) if f.init)

    @classmethod
    def from_table(
        cls, table: Mapping[str, Any], section: str, extra_keys: tuple[str, ...] | None = None
    ) -> Law:
        """Build the law from a scene table (without its ``law`` key).

        Errors name ``section.key``: unknown keys get a "did you mean", values of the wrong
        type (by the field's annotation: a ``float`` field takes a number, not a string or a
        boolean) or out of range say what was expected and what was given. ``extra_keys``
        are the other keys the section may hold, named in "known keys" hints (default: the
        ``law`` key of a law table).
        """
        if not isinstance(table, Mapping):
            raise SceneError(section, "a table of parameters", table)
        known = cls.parameter_names()
        for key in table:
            if key not in known:
                extra = cls._extra_keys if extra_keys is None else extra_keys
                raise UnknownKeyError(f"{section}.{key}", [*known, *extra])
        kinds = _field_kinds(cls)
        table = dict(table)
        for key, value in table.items():
            expected = _type_problem(kinds.get(key), value)
            if expected:
                raise SceneError(f"{section}.{key}", expected, value)
            k = kinds.get(key, ())
            if type(value) is int and float in k and int not in k:
                table[key] = float(value)  # TOML's 3 for a float parameter
        for f in attrs.fields(cls):
            if f.init and f.default is attrs.NOTHING and f.alias not in table:
                raise SceneError(f"{section}.{f.alias}", "a value (no default)", None)
        try:
            law = cls(**table)
        except (ValueError, TypeError) as exc:
            key, expected, given = _explain(exc, cls, table)
            if not key and not cls.__module__.startswith("granflow."):
                raise  # a plugin's own failure, not a bad value: the registry names the plugin
            raise SceneError(f"{section}.{key}" if key else section, expected, given) from None
        try:
            law.validate()
        except SceneError as exc:
            raise SceneError(f"{section}.{exc.key}", exc.expected, exc.given) from None
        except ValueError as exc:
            raise SceneError(section, "consistent parameters", None, str(exc)) from None
        return law

    #: keys a scene table may hold beside the parameters (laws: their ``law`` name)
    _extra_keys: ClassVar[tuple[str, ...]] = ("law",)

    #: the law's compiled kernel (:mod:`granflow.laws.kernels`): a ``@numba.njit(cache=True)``
    #: function, or ``"module:function"`` to import it only when an engine needs it; None
    #: runs the law on the Python fallback
    kernel: ClassVar[Any] = None
    #: the ``typing.NamedTuple`` of floats the kernel takes as its parameters
    Parameters: ClassVar[Any] = None

    def kernel_parameters(self) -> tuple:
        """The kernel's parameters: ``Parameters`` filled from the fields of the same names
        (override when the kernel needs derived values, e.g. a resolved ``"auto"``)."""
        if self.Parameters is None:
            return ()
        return self.Parameters(*(float(getattr(self, f)) for f in self.Parameters._fields))

    def validate(self) -> None:
        """Checks across fields; raise :class:`SceneError` with the bare key name."""

    def to_table(self) -> dict[str, Any]:
        """The scene table of this law (``law`` key first), plain JSON/TOML values."""
        out: dict[str, Any] = {"law": self.name or type(self).__name__}
        for f in attrs.fields(type(self)):
            if f.init:
                out[f.alias] = getattr(self, f.name)
        return out


def _field_kinds(cls) -> dict[str, tuple[type, ...]]:
    """The plain types each field's annotation admits (``float | str`` -> (float, str));
    fields with other annotations are not type-checked here (their validators do it)."""
    import types
    import typing

    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that cannot be evaluated: leave it to the validators
        return {}
    out = {}
    plain = (bool, int, float, str, type(None))
    for f in attrs.fields(cls):
        t = hints.get(f.name)
        args = (
            typing.get_args(t)
            if isinstance(t, types.UnionType) or (typing.get_origin(t) is typing.Union)
            else (t,)
        )
        if args and all(a in plain for a in args):
            out[f.alias] = tuple(args)
    return out


def _type_problem(kinds, value) -> str:
    """What was expected, if ``value`` does not fit the plain types ``kinds``; else ''."""
    if not kinds:
        return ""
    if isinstance(value, bool):
        ok = bool in kinds
    elif isinstance(value, int):
        ok = int in kinds or float in kinds
    elif isinstance(value, float):
        ok = float in kinds
    else:
        ok = any(isinstance(value, k) for k in kinds if k not in (bool, int, float))
    if ok:
        return ""
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    return " or ".join(names[k] for k in kinds if k in names)


def _explain(exc: Exception, cls, table):
    """Turn a validator's error into (key, expected, given).

    granflow's validators raise ``ValueError("expected|given")``; attrs' own raise with
    their own messages, which are kept."""
    # attrs does not say which field failed; find it by re-validating field by field
    for f in attrs.fields(cls):
        if f.alias in table and f.validator is not None:
            try:
                f.validator(None, f, table[f.alias])
            except (ValueError, TypeError) as sub:
                text = str(sub.args[0]) if sub.args else str(sub)
                exp, sep, _ = text.partition("|")
                return f.alias, exp if sep else f"a valid value ({text})", table[f.alias]
    text = str(exc)
    exp, sep, given = text.partition("|")
    return "", exp if sep else f"valid parameters ({text})", given or None
