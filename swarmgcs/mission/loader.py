"""Typed YAML loading: frozen dataclasses from a YAML file, with one-line errors.

Every error names the file, the key path and, where YAML gives it, the line:
``missions/tunnel.yaml:42: trigger.delta_min_m: must be > 0, got -0.1``.

Field constraints live in the dataclass field metadata (see :func:`swarmgcs.mission.fields.param`), so the schema is
the single source of truth for types, defaults and ranges.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from swarmgcs.errors import MissionError

T = TypeVar("T")


class _Lines:
    """Line numbers (1-based) of every key path in a YAML document."""

    def __init__(self) -> None:
        self.by_path: dict[str, int] = {}

    def get(self, path: str) -> int | None:
        while path:
            if path in self.by_path:
                return self.by_path[path]
            cut = max(path.rfind("."), path.rfind("["))
            path = path[:cut] if cut > 0 else ""
        return self.by_path.get("")


def _to_python(node: yaml.Node, path: str, lines: _Lines, file: str) -> Any:
    """Convert a composed YAML node to plain Python, recording each key's line."""
    lines.by_path.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Any] = {}
        for key_node, value_node in node.value:
            key = key_node.value
            if not isinstance(key_node, yaml.ScalarNode):
                raise MissionError(file, path, "keys must be plain names", key_node.start_mark.line + 1)
            sub = f"{path}.{key}" if path else key
            if key in out:
                raise MissionError(file, sub, "duplicate key", key_node.start_mark.line + 1)
            lines.by_path[sub] = key_node.start_mark.line + 1
            out[key] = _to_python(value_node, sub, lines, file)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_to_python(v, f"{path}[{i}]", lines, file) for i, v in enumerate(node.value)]
    return yaml.SafeLoader(" ").construct_object(node, deep=True)  # scalar with YAML typing


def read_yaml(path: str | Path) -> tuple[Any, _Lines]:
    """Read and compose a YAML file; raise :class:`MissionError` for I/O or syntax problems."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(file, "", "no such file") from None
    except OSError as exc:
        raise MissionError(file, "", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise MissionError(file, "", "not UTF-8 text") from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = (exc.problem or exc.context or "syntax error").strip()
        raise MissionError(file, "", f"YAML syntax error: {problem}", line) from None
    except yaml.YAMLError as exc:
        raise MissionError(file, "", f"YAML error: {exc}") from None
    lines = _Lines()
    if node is None:
        return {}, lines
    return _to_python(node, "", lines, file), lines


class _Builder:
    def __init__(self, file: str, lines: _Lines) -> None:
        self.file = file
        self.lines = lines

    def fail(self, path: str, message: str) -> typing.NoReturn:
        raise MissionError(self.file, path, message, self.lines.get(path))

    def build(self, tp: Any, value: Any, path: str) -> Any:
        origin = get_origin(tp)
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            return self.build_dataclass(tp, value, path)
        if tp is Any:
            return value
        if origin is Literal:
            choices = get_args(tp)
            if value not in choices:
                self.fail(path, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
            return value
        if origin in (typing.Union, types.UnionType):
            args = get_args(tp)
            if value is None and type(None) in args:
                return None
            errors = []
            for arg in args:
                if arg is type(None):
                    continue
                try:
                    return self.build(arg, value, path)
                except MissionError as exc:
                    errors.append((arg, exc))
            # Of several forms (a family's number, [lo, hi] or {one_of: [...]}), report the error
            # of the one written: a list against the tuple, a mapping against the dataclass.
            same = [e for a, e in errors if _same_kind(a, value)]
            if len(errors) == 1 or len(same) == 1:
                first = (same or [errors[0][1]])[0]
                raise MissionError(self.file, first.key_path, first.reason, first.line)
            self.fail(path, f"invalid value {value!r}")
        if origin is tuple:
            args = get_args(tp)
            if not isinstance(value, list):
                self.fail(path, f"must be a list, got {_kind(value)}")
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(self.build(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
            if len(value) != len(args):
                self.fail(path, f"must have {len(args)} items, got {len(value)}")
            return tuple(self.build(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
        if tp is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(path, f"must be a number, got {_kind(value)}")
            if not math.isfinite(value):
                self.fail(path, f"must be finite, got {value}")
            return float(value)
        if tp is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(path, f"must be an integer, got {_kind(value)}")
            return value
        if tp is bool:
            if not isinstance(value, bool):
                self.fail(path, f"must be true or false, got {_kind(value)}")
            return value
        if tp is str:
            if not isinstance(value, str):
                self.fail(path, f"must be a string, got {_kind(value)}")
            return value
        raise TypeError(f"unsupported schema type {tp!r} at {path}")  # a bug in the schema

    def build_dataclass(self, cls: type[T], value: Any, path: str) -> T:
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            self.fail(path, f"must be a mapping, got {_kind(value)}")
        hints = get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
        for key in value:
            if key not in fields:
                sub = f"{path}.{key}" if path else str(key)
                near = _suggest(str(key), fields)
                self.fail(sub, f"unknown key{near}")
        kwargs: dict[str, Any] = {}
        for name, f in fields.items():
            sub = f"{path}.{name}" if path else name
            if name not in value:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    self.fail(sub, "missing required key")
                continue
            built = self.build(hints[name], value[name], sub)
            self.check_range(f, built, sub)
            kwargs[name] = built
        try:
            obj = cls(**kwargs)
        except ValueError as exc:  # cross-field checks in __post_init__: "key: message"
            key, _, msg = str(exc).partition(": ")
            full = f"{path}.{key}" if path and msg else (key if msg else path)
            self.fail(full, msg or str(exc))
        return obj

    def check_range(self, f: dataclasses.Field[Any], value: Any, path: str) -> None:
        items = value if isinstance(value, tuple) else (value,)
        for v in items:
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                continue
            m = f.metadata
            if "gt" in m and not v > m["gt"]:
                self.fail(path, f"must be > {m['gt']}, got {v}")
            if "ge" in m and not v >= m["ge"]:
                self.fail(path, f"must be >= {m['ge']}, got {v}")
            if "lt" in m and not v < m["lt"]:
                self.fail(path, f"must be < {m['lt']}, got {v}")
            if "le" in m and not v <= m["le"]:
                self.fail(path, f"must be <= {m['le']}, got {v}")


def _same_kind(tp: Any, value: Any) -> bool:
    """Whether ``value`` is written in the form of ``tp``: a list for a tuple, a mapping for a
    dataclass, anything else for a scalar type."""
    if get_origin(tp) is tuple:
        return isinstance(value, list)
    if dataclasses.is_dataclass(tp):
        return isinstance(value, Mapping)
    return not isinstance(value, (list, Mapping))


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return {dict: "a mapping", list: "a list", str: f"the string {value!r}", bool: f"{value}"}.get(
        type(value), f"{type(value).__name__} {value!r}"
    )


def _suggest(key: str, fields: Mapping[str, Any]) -> str:
    import difflib

    close = difflib.get_close_matches(key, list(fields), n=1)
    return f" (did you mean {close[0]!r}?)" if close else f" (allowed: {', '.join(fields)})"


def load_dataclass(cls: type[T], path: str | Path) -> T:
    """Load ``path`` into the frozen dataclass ``cls``; raise :class:`MissionError` on any problem."""
    data, lines = read_yaml(path)
    return _Builder(str(path), lines).build_dataclass(cls, data, "")
