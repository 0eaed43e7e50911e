"""The scene schema engine: the kinds of TOML values, their ranges, and the
messages that name a bad one.

A scene table is a frozen dataclass whose fields are the rows of the schema:
``key(kind, default, check)`` pairs a converter (``number``, ``vec3``, ...;
it raises ``BadType`` saying what was expected) with a check (``within``,
``one_of``, ...; it returns what is wrong, or None). ``parse_table`` turns a
TOML table into such a dataclass, or raises ``SceneError`` naming the file,
the table and the key. The tables themselves are in ``weir.scene``; the
``--set`` overrides (``weir.overrides``) are checked by the same rows.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import math
import re
from dataclasses import field
from pathlib import Path
from typing import Any, Callable, NoReturn

from .errors import WeirError


#: The default of a row that must be given.
REQUIRED = dataclasses.MISSING
#: A check returns what is wrong with a converted value, or None.
Check = Callable[[Any], "str | None"]


class SceneError(WeirError):
    """A scene that cannot be simulated; the message names the file and key."""


class BadType(Exception):
    """Raised by a kind converter; the text says what was expected."""


# Kinds: convert a TOML value to its Python form or raise BadType.


def number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadType("a number")
    if not math.isfinite(value):
        raise BadType("a finite number")
    return float(value)


def integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadType("an integer")
    return value


def boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise BadType("true or false")
    return value


def string(value: Any) -> str:
    if not isinstance(value, str):
        raise BadType("a string")
    return value


def vec3(value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise BadType("a list of 3 numbers")
    try:
        return tuple(number(v) for v in value)
    except BadType as e:  # "finite" when the list holds nan or inf
        raise BadType("a list of 3 finite numbers" if "finite" in str(e)
                       else "a list of 3 numbers") from None


def vec2(value: Any) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise BadType("a list of 2 numbers")
    try:
        return tuple(number(v) for v in value)
    except BadType as e:
        raise BadType("a list of 2 finite numbers" if "finite" in str(e)
                       else "a list of 2 numbers") from None


def strings(value: Any) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise BadType("a list of strings")
    return tuple(value)


def scale3(value: Any) -> tuple[float, float, float]:
    try:
        return vec3(value) if isinstance(value, (list, tuple)) else (number(value),) * 3
    except BadType as e:
        raise BadType("a finite number or a list of 3 finite numbers" if "finite" in str(e)
                       else "a number or a list of 3 numbers") from None


# Checks: what is wrong with a converted value, or None.

def at_least(low: float) -> Check:
    return lambda value: None if value >= low else f"must be >= {low}"


def open_interval(low: float, high: float) -> Check:
    return lambda value: None if low < value < high else f"must be > {low} and < {high}"


def closed_interval(low: float, high: float) -> Check:
    return lambda value: None if low <= value <= high else f"must be between {low} and {high}"


def short(x: float) -> str:
    """1e-06 as 1e-6, 1e+07 as 1e7, 10000 as 10000."""
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + m.group(1).replace("+", "") + m.group(2),
                  f"{x:g}")


def within(low: float, high: float, unit: str = "") -> Check:
    """A sensible range (docs/scene.md, "Ranges"): outside it a value is a typo, or
    beyond what float32, which the core computes in, can hold."""
    unit = f" {unit}" if unit else ""
    return lambda value: (None if low <= value <= high
                          else f"must be between {short(low)} and {short(high)}{unit}")


def zero_or_within(low: float, high: float, unit: str = "") -> Check:
    inner = within(low, high, unit)
    return lambda value: None if value == 0 else (
        None if inner(value) is None else inner(value).replace("must be", "must be 0 or"))


def each_within(limit: float, unit: str) -> Check:
    unit = f" {unit}" if unit else ""
    return lambda value: (None if all(abs(v) <= limit for v in value)
                          else f"must be within {short(limit)}{unit} of 0 on every axis")


def one_of(*choices: str) -> Check:
    listed = ", ".join(json.dumps(c) for c in choices)
    return lambda value: None if value in choices else f"must be one of {listed}"


def each_one_of(*choices: str) -> Check:
    listed = ", ".join(json.dumps(c) for c in choices)
    def check(value):
        unknown = [v for v in value if v not in choices]
        if unknown:
            return f"{json.dumps(unknown[0])} is not one of {listed}"
        return None if len(set(value)) == len(value) else "lists a face twice"
    return check


def visible(value: str) -> str | None:
    return None if value.strip() else "must contain at least one visible character"


def key(kind: Callable[[Any], Any], default: Any = REQUIRED, check: Check | None = None):
    """A schema row: a dataclass field with its TOML kind, default and check."""
    meta = {"kind": kind, "check": check}
    if default is REQUIRED:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def fail(path: Path | None, message: str) -> NoReturn:
    """Raise the SceneError of ``message``, prefixed with the scene file."""
    raise SceneError(f"{path}: {message}" if path is not None else message)


def label(name: str, index: int | None = None) -> str:
    """How messages name a table: ``[name]``, or ``[[name]] #index``."""
    return f"[{name}]" if index is None else f"[[{name}]] #{index}"


def suggest(word: str, choices: list[str], show: Callable[[str], str] = repr) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    if close:
        return f" (did you mean {show(close[0])}?)"
    return " (valid: " + ", ".join(show(c) for c in choices) + ")"


def fields(cls: type) -> dict[str, dataclasses.Field]:
    """A table's schema rows by key."""
    return {f.name: f for f in dataclasses.fields(cls)}


def parse_table(data: Any, cls: type, where: str, path: Path | None,
                replaced: dict[str, str] | None = None):
    """The table ``data`` as an instance of ``cls``, every key converted and
    checked; ``replaced`` maps keys that are gone to what to write instead."""
    if not isinstance(data, dict):
        fail(path, f"{where} must be a table")
    known = fields(cls)
    replaced = replaced or {}
    for name in data:
        if name in replaced and name not in known:
            fail(path, f"{where} {name} is no longer a key: use {replaced[name]}")
        if name not in known:
            fail(path, f"{where} unknown key '{name}'" + suggest(name, list(known)))
    values = {}
    for name, f in known.items():
        if name in data:
            values[name] = parse_value(data[name], f, f"{where} {name}", path)
        elif f.default is REQUIRED:
            fail(path, f"{where} is missing the key '{name}'")
    return cls(**values)


def parse_value(raw: Any, f: dataclasses.Field, where: str, path: Path | None) -> Any:
    """``raw`` converted by its row's kind and checked by its check."""
    try:
        value = f.metadata["kind"](raw)
    except BadType as e:
        fail(path, f"{where}: expected {e}, got {describe(raw)}")
    check = f.metadata["check"]
    problem = check(value) if check else None
    if problem:
        fail(path, f"{where} = {show(raw)}: {problem}")
    return value


def show(value: Any) -> str:
    """A value as TOML would spell it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(show(v) for v in value) + "]"
    if isinstance(value, dict):
        return "a table"
    return repr(value)


def describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"the boolean {show(value)}"
    if isinstance(value, str):
        return f"the string {show(value)}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, (list, tuple)):
        return f"the list {show(value)}"
    return show(value)
