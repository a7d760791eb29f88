"""Typed configuration trees: dataclasses loaded from TOML, overridable with ``key=value``.

A configuration section is a dataclass whose fields carry their constraints in
``field(metadata=...)`` (built with :func:`param`).  The same machinery serves the
recorder's whole tree and the SLAM section that replay re-runs, so a log's stored
TOML can be read back by either side.

Field metadata keys:
    key:     name in TOML and on the command line (default: the field name); SLAM
             uses RTAB-Map's names here, e.g. ``Grid/CellSize``.
    range:   inclusive ``(lo, hi)`` for numbers; ``None`` for an open end.
    choices: the allowed values of a string.
    doc:     one line that explains the parameter.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import tomllib
from typing import Any, Iterable, get_type_hints


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the key."""


_UNSET = object()


def param(default: Any, doc: str = "", *, key: str | None = None,
          range: tuple[float | None, float | None] | None = None,
          choices: Iterable[str] | None = None, absent: Any = _UNSET) -> Any:
    """Declare a configuration field.

    Args:
        default: default value (lists are copied per instance).
        doc: one-line explanation.
        key: external name, if not the field name.
        range: inclusive bounds for numbers.
        choices: allowed values for strings.
        absent: the value a recorded configuration that has the field's section but not the
            field ran with (the code before the field existed), where that is not ``default``:
            a default changed later must not change what replaying an older log does.

    Returns:
        A dataclass field.
    """
    meta: dict[str, Any] = {"doc": doc}
    if key is not None:
        meta["key"] = key
    if range is not None:
        meta["range"] = range
    if choices is not None:
        meta["choices"] = tuple(choices)
    if absent is not _UNSET:
        meta["absent"] = absent
    if isinstance(default, list):
        return dataclasses.field(default_factory=functools.partial(list, default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("key", f.name)


def _fields(cls_or_obj: Any) -> list[dataclasses.Field]:
    return list(dataclasses.fields(cls_or_obj))


def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _suggest(bad: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(bad, valid, n=3, cutoff=0.5)
    if close:
        return f"did you mean {', '.join(close)}?"
    return f"valid keys: {', '.join(sorted(valid))}"


def _coerce(path: str, tp: Any, value: Any, f: dataclasses.Field) -> Any:
    """Check one scalar against its declared type and constraints."""
    origin = getattr(tp, "__origin__", None)
    if origin is list:
        (item_tp,) = tp.__args__
        if not isinstance(value, list):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        return [_coerce(f"{path}[{i}]", item_tp, v, f) for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{path}: expected an integer, got {value!r}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{path}: expected a finite number, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
    rng = f.metadata.get("range")
    if rng is not None and tp in (int, float):
        lo, hi = rng
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            lo_s = "-inf" if lo is None else repr(lo)
            hi_s = "inf" if hi is None else repr(hi)
            raise ConfigError(f"{path}: {value!r} is out of range [{lo_s}, {hi_s}]")
    choices = f.metadata.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{path}: {value!r} is not one of {', '.join(map(str, choices))}")
    return value


def from_dict(cls: type, data: dict[str, Any], prefix: str = "", recorded: bool = False) -> Any:
    """Build a configuration object from nested dicts, validating every key.

    Args:
        cls: the dataclass of the tree (or of one section).
        data: nested mapping, as ``tomllib`` returns; missing keys take defaults.
        prefix: dotted path of ``cls`` inside the whole tree, for messages.
        recorded: ``data`` is what a log recorded: a missing key whose field declares an
            ``absent`` value (:func:`param`) takes that, what the code that wrote the log ran.

    Returns:
        An instance of ``cls``.

    Raises:
        ConfigError: an unknown key, a wrong type or an out-of-range value.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a table, got {data!r}")
    hints = _hints(cls)
    by_key = {_key(f): f for f in _fields(cls)}
    kwargs: dict[str, Any] = {}
    for k, v in data.items():
        path = f"{prefix}{k}"
        f = by_key.get(k)
        if f is None:
            raise ConfigError(f"unknown key {path!r}: {_suggest(k, list(by_key))}")
        tp = hints[f.name]
        if _is_section(tp):
            kwargs[f.name] = from_dict(tp, v, prefix=f"{path}.", recorded=recorded)
        else:
            kwargs[f.name] = _coerce(path, tp, v, f)
    if recorded:
        for f in _fields(cls):
            if f.name not in kwargs and "absent" in f.metadata:
                kwargs[f.name] = f.metadata["absent"]
    return cls(**kwargs)


def to_dict(obj: Any) -> dict[str, Any]:
    """Nested dict of a configuration object, keyed by external names."""
    out: dict[str, Any] = {}
    for f in _fields(obj):
        v = getattr(obj, f.name)
        out[_key(f)] = to_dict(v) if dataclasses.is_dataclass(v) else (list(v) if isinstance(v, list) else v)
    return out


def _toml_key(k: str) -> str:
    if k and all(c.isalnum() or c in "_-" for c in k):
        return k
    return '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def to_toml(obj: Any) -> str:
    """TOML text of a configuration object; reads back to an equal object.

    Args:
        obj: a configuration dataclass instance.

    Returns:
        Deterministic TOML text (fields in declaration order).
    """
    return dict_to_toml(to_dict(obj))


def dict_to_toml(data: dict[str, Any]) -> str:
    """TOML text of nested dicts of scalars and lists (tables after a table's scalars)."""
    lines: list[str] = []

    def emit(d: dict[str, Any], path: list[str]) -> None:
        scalars = [(k, v) for k, v in d.items() if not isinstance(v, dict)]
        tables = [(k, v) for k, v in d.items() if isinstance(v, dict)]
        if path and scalars:
            if lines:
                lines.append("")
            lines.append("[" + ".".join(_toml_key(p) for p in path) + "]")
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in tables:
            emit(v, path + [k])

    emit(data, [])
    return "\n".join(lines) + "\n"


def from_toml(cls: type, text: str) -> Any:
    """Parse TOML text into a configuration object.

    Raises:
        ConfigError: the text is not TOML, or a key or value is invalid.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"not valid TOML: {err}") from err
    return from_dict(cls, data)


def _parse_value(text: str) -> Any:
    """A command-line value: TOML syntax where it parses, else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(obj: Any, overrides: Iterable[str]) -> Any:
    """Return a copy of ``obj`` with ``key=value`` overrides applied and validated.

    Keys are dotted paths (``explore.gain_scale=0.5``); within a section a key may
    contain ``/`` (``slam.Grid/CellSize=0.1``).

    Raises:
        ConfigError: malformed override, unknown key or invalid value.
    """
    data = to_dict(obj)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not key=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        node = data
        for i, p in enumerate(parts[:-1]):
            if p not in node or not isinstance(node[p], dict):
                scope = [k for k, v in node.items() if isinstance(v, dict)]
                where = ".".join(parts[:i + 1])
                if not scope:  # a flat section: the dotted part is a key that does not exist
                    raise ConfigError(f"unknown key {key!r}: {_suggest(key, list(node))}")
                raise ConfigError(f"unknown section {where!r}: {_suggest(p, scope)}")
            node = node[p]
        last = parts[-1]
        if last not in node:
            # suggestions name the whole key, section included (slam.Grid/CellSize)
            prefix = ".".join(parts[:-1])
            names = {(f"{prefix}.{k}" if prefix else k): k for k in node}
            close = difflib.get_close_matches(last, list(names.values()), n=3, cutoff=0.5)
            hint = (f"did you mean {', '.join(f'{prefix}.{c}' if prefix else c for c in close)}?" if close
                    else f"valid keys: {', '.join(sorted(names))}")
            raise ConfigError(f"unknown key {key!r}: {hint}")
        if isinstance(node[last], dict):
            raise ConfigError(f"{key!r} is a section, not a value")
        node[last] = _parse_value(raw.strip())
    return from_dict(type(obj), data)


def choices_of(cls: type, name: str) -> tuple[str, ...]:
    """The declared choices of a string parameter (for a command line's ``choices=``)."""
    for f in _fields(cls):
        if f.name == name and "choices" in f.metadata:
            return tuple(f.metadata["choices"])
    raise KeyError(f"{cls.__name__}.{name} declares no choices")


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Rows (key, type, default, doc) of every parameter, for documentation tables."""
    rows = []
    hints = _hints(cls)
    inst = cls()
    for f in _fields(cls):
        tp = hints[f.name]
        if _is_section(tp):
            rows.extend(describe(tp, prefix=f"{prefix}{_key(f)}."))
            continue
        extra = ""
        if "range" in f.metadata:
            lo, hi = f.metadata["range"]
            extra = f" [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
        if "choices" in f.metadata:
            extra = " {" + ", ".join(f.metadata["choices"]) + "}"
        tname = getattr(tp, "__name__", str(tp))
        rows.append((prefix + _key(f), tname + extra, repr(getattr(inst, f.name)), f.metadata.get("doc", "")))
    return rows
