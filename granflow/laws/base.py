"""Common machinery of the laws: build from a scene table, validate, round-trip."""

from __future__ import annotations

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
    def from_table(cls, table: dict[str, Any], section: str) -> Law:
        """Build the law from a scene table (without its ``law`` key).

        Errors name ``section.key``: unknown keys get a "did you mean", wrong values say
        what was expected.
        """
        known = cls.parameter_names()
        for key in table:
            if key not in known:
                raise UnknownKeyError(f"{section}.{key}", [*known, "law"])
        try:
            law = cls(**table)
        except ValueError as exc:
            key, expected, given = _explain(exc, cls, table)
            raise SceneError(f"{section}.{key}", expected, given) from None
        except TypeError as exc:  # a required parameter is missing
            raise SceneError(
                section, f"the parameters {', '.join(known)}", None, str(exc)
            ) from None
        try:
            law.validate()
        except SceneError as exc:
            raise SceneError(f"{section}.{exc.key}", exc.expected, exc.given) from None
        return law

    def validate(self) -> None:
        """Checks across fields; raise :class:`SceneError` with the bare key name."""

    def to_table(self) -> dict[str, Any]:
        """The scene table of this law (``law`` key first), plain JSON/TOML values."""
        out: dict[str, Any] = {"law": self.name or type(self).__name__}
        for f in attrs.fields(type(self)):
            if f.init:
                out[f.alias] = getattr(self, f.name)
        return out


def _explain(exc: ValueError, cls, table):
    """Turn a validator's ``"expected|given"`` message into (key, expected, given)."""
    text = str(exc)
    # attrs does not say which field failed; find it by re-validating field by field
    for f in attrs.fields(cls):
        if f.alias in table and f.validator is not None:
            try:
                f.validator(None, f, table[f.alias])
            except ValueError as sub:
                exp, _, _ = str(sub).partition("|")
                return f.alias, exp, table[f.alias]
    exp, _, given = text.partition("|")
    return "?", exp, given or None
