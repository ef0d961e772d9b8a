"""The raw table of a scene: read from a TOML file, a built-in name or a mapping, its values
checked for what no scene key takes, and ``--set section.key=value`` overrides applied.

:func:`read_scene_table` gives the table :func:`granflow.load_scene` then checks and resolves
(:mod:`granflow.scene`); :func:`parse_override` reads one ``--set`` item (a TOML value, else a
string), :func:`apply_overrides` applies them. Errors are
:class:`~granflow.errors.GranflowError` (a file that cannot be read or parsed) or
:class:`~granflow.errors.SceneError` naming the key.
"""

from __future__ import annotations

import codecs
import copy
import os
import re
import stat
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError, SceneError


def builtin_scenes() -> dict[str, Path]:
    """Names and paths of the built-in scenes."""
    root = resources.files("granflow") / "scenes"
    return {Path(p.name).stem: Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def file_kind(path: str | Path) -> str:
    """What is at ``path``: ``"a directory"``, ``"a regular file"``, ``"a character device"``
    (``/dev/null``), ``"a named pipe"``, ...; ``""`` if nothing is there."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return ""
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a named pipe"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"  # pragma: no cover


#: deepest nesting of lists and tables a scene may hold (the built-ins nest 3 levels)
MAX_DEPTH = 32
#: TOML integers are 64-bit: larger ones are refused rather than overflowing a float later
INT_LIMIT = 2**63


def check_values(table: Any, where: str = "") -> None:
    """Refuse values no scene key takes, before anything recurses into them or converts them
    to floats: nesting deeper than :data:`MAX_DEPTH` levels and integers outside TOML's 64-bit
    range (a 400-digit integer). Iterative, so a 2000-deep list is an error, not a
    RecursionError."""
    stack = [(table, where, 0)]
    while stack:
        node, key, depth = stack.pop()
        if isinstance(node, Mapping) or (isinstance(node, (list, tuple)) and node):
            if depth >= MAX_DEPTH:
                top = re.split(r"\[", key, maxsplit=1)[0] or "scene"
                raise SceneError(
                    top, f"lists and tables nested at most {MAX_DEPTH} levels deep", "deeper"
                )
            items = node.items() if isinstance(node, Mapping) else enumerate(node)
            for k, v in items:
                sub = (
                    (f"{key}.{k}" if key else str(k))
                    if isinstance(node, Mapping)
                    else f"{key}[{k}]"
                )
                stack.append((v, sub, depth + 1))
        elif isinstance(node, int) and not isinstance(node, bool):
            if not -INT_LIMIT <= node < INT_LIMIT:
                raise SceneError(
                    key or "scene",
                    "an integer within TOML's 64-bit range (|n| < 2^63; write a larger number "
                    "as a float, such as 1e30)",
                    node,
                )


def _decode(data: bytes, path: Path) -> str:
    """The text of a TOML file (UTF-8, a UTF-8 byte-order mark allowed); other encodings are a
    one-line error saying what the file looks like."""
    for bom, name in (
        (codecs.BOM_UTF32_LE, "UTF-32"),
        (codecs.BOM_UTF32_BE, "UTF-32"),
        (codecs.BOM_UTF16_LE, "UTF-16"),
        (codecs.BOM_UTF16_BE, "UTF-16"),
    ):
        if data.startswith(bom):
            raise GranflowError(
                f"scene file {path}: is {name} text; TOML files are UTF-8 (save it as UTF-8)"
            )
    if b"\x00" in data:
        raise GranflowError(
            f"scene file {path}: holds NUL bytes (UTF-16 text or a binary file?); TOML files "
            "are UTF-8 text"
        )
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise GranflowError(
            f"scene file {path}: is not UTF-8 text (byte 0x{data[exc.start]:02x} on line "
            f"{line}); TOML files are UTF-8 (save it as UTF-8)"
        ) from None


def _toml(text: str, what: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GranflowError(f"{what}: invalid TOML: {exc}") from None
    except RecursionError:
        raise GranflowError(
            f"{what}: lists or tables nested too deeply (a scene nests at most {MAX_DEPTH} levels)"
        ) from None


def read_scene_table(source: str | Path | Mapping) -> tuple[dict[str, Any], str]:
    """The raw table of a scene given as a mapping, a TOML path or a built-in name."""
    if isinstance(source, Mapping):
        check_values(source)
        return copy.deepcopy(dict(source)), "<dict>"
    text = str(source)
    builtins = builtin_scenes()
    if not text.strip():
        raise GranflowError(
            f"scene {text!r}: expected a TOML file or a built-in name "
            f"({', '.join(sorted(builtins))}), got an empty name"
        )
    path = Path(text)
    kind = file_kind(path)
    if text in builtins and kind != "a regular file":
        path = builtins[text]
    elif kind == "a directory":
        raise GranflowError(f"scene {text!r} is a directory, not a TOML file")
    elif kind and kind not in ("a regular file", "a named pipe"):
        raise GranflowError(f"scene {text!r} is {kind}, not a TOML file")
    elif not kind:
        import difflib

        near = difflib.get_close_matches(text, list(builtins), n=1)
        hint = f"; did you mean the built-in '{near[0]}'?" if near else ""
        raise GranflowError(
            f"scene {text!r} is neither a file nor a built-in scene "
            f"(built-in: {', '.join(sorted(builtins))}){hint}"
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise GranflowError(f"scene file {path}: cannot be read: {exc}") from None
    table = _toml(_decode(data, path), f"scene file {path}")
    check_values(table)
    return table, str(path)


def parse_override(item: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> (``"section.key"``, value); TOML values, else a string."""
    if "=" not in item:
        raise GranflowError(f"--set {item!r}: expected section.key=value")
    key, _, raw = item.partition("=")
    key, raw = key.strip(), raw.strip()
    if not key:
        raise GranflowError(f"--set {item!r}: expected section.key=value")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except RecursionError:
        raise GranflowError(
            f"--set {key}=...: the value's lists or tables are nested too deeply (a scene "
            f"nests at most {MAX_DEPTH} levels)"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        if re.fullmatch(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", raw):
            value = float(raw)  # numbers TOML does not take, such as .05 or 1.
        elif raw[:1] in ("[", "{", '"', "'"):
            # meant as a TOML list, table or quoted string
            raise GranflowError(f"--set {item!r}: the value is not valid TOML ({exc})") from None
        else:
            value = raw  # a bare word or a quantity such as 2 mPa*s: a string
    check_values(value, key)
    return key, value


def apply_overrides(table: dict[str, Any], overrides) -> dict[str, Any]:
    """Apply ``section.key`` overrides (a mapping or ``"k=v"`` strings) to a raw table."""
    if overrides is None:
        return table
    if isinstance(overrides, str):
        overrides = [overrides]
    items = list(
        overrides.items() if isinstance(overrides, Mapping) else map(parse_override, overrides)
    )
    # a law change resets that law's parameters: apply it before the parameters given with it
    items.sort(key=lambda kv: not str(kv[0]).endswith(".law"))
    for key, value in items:
        parts = key.split(".")
        node = table
        for n, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise SceneError(".".join(parts[: n + 1]), "a table", nxt)
            node = nxt
        # changing a law resets its parameters (those given with the change come after it)
        if parts[-1] == "law" and node.get("law") not in (None, value):
            for k in list(node):
                if k != "law":
                    del node[k]
        if parts[0] == "protocol" and len(parts) == 2:
            for group in EXCLUSIVE_PROTOCOL_KEYS:
                if parts[1] in group:
                    for other in group:
                        node.pop(other, None)
        node[parts[-1]] = value
    return table


#: protocol keys of which a scene gives one; an override of one replaces the others
EXCLUSIVE_PROTOCOL_KEYS = (
    ("J_initial", "pressure_initial"),
    ("J_final", "pressure_final", "shear_rate_final", "schedule"),
)
