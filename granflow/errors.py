"""Errors raised by granflow.

Every error a user can cause with a scene or a command line is a :class:`GranflowError`; the CLI
prints its one-line message and exits with a non-zero status instead of a traceback.
"""

from __future__ import annotations

#: longest given value quoted whole in a message (a 400-digit number is shortened)
MAX_GIVEN = 120


def shorten(value: object, limit: int = MAX_GIVEN) -> str:
    """``repr(value)``, its middle cut out if it is longer than ``limit`` characters."""
    text = repr(value)
    if len(text) <= limit:
        return text
    half = (limit - 5) // 2
    return f"{text[:half]}...{text[-half:]} ({len(text)} characters)"


class GranflowError(Exception):
    """Base class of the errors a user can cause (bad input, impossible run)."""

    exit_code = 2


class SceneError(GranflowError, ValueError):
    """A scene key has a wrong value.

    The message names the key (``section.key``), what was expected and what was given.
    """

    def __init__(self, key: str, expected: str, given: object = None, hint: str = ""):
        self.key = key
        self.expected = expected
        self.given = given
        msg = f"scene key '{key}': expected {expected}"
        if given is not None:
            msg += f", got {shorten(given)}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


class UnknownKeyError(SceneError):
    """A scene section holds a key granflow does not know."""

    def __init__(self, key: str, known: list[str] | tuple[str, ...]):
        import difflib

        leaf = key.rsplit(".", 1)[-1]
        near = difflib.get_close_matches(leaf, list(known), n=1)
        hint = f"did you mean '{near[0]}'?" if near else ""
        self.key = key
        self.expected = "one of " + ", ".join(sorted(known))
        self.given = leaf
        msg = f"scene key '{key}' is not known"
        msg += f"; {hint}" if hint else f"; known keys here: {', '.join(sorted(known))}"
        GranflowError.__init__(self, msg)


class LawNotFoundError(GranflowError, LookupError):
    """A law name is not registered in its entry-point group."""


class PluginError(GranflowError):
    """A registered law or solver is broken: it fails to import, is not a class of its
    entry-point group's kind, or fails when granflow builds it from a scene.

    The message names the entry point, its group and the distribution (and version) that
    registered it; the CLI exits with 3 (the scene may be fine: the plugin cannot go on).
    """

    exit_code = 3


class SolverError(GranflowError, RuntimeError):
    """A solver could not advance the state (Newton failure, step too small, ...)."""

    exit_code = 3
