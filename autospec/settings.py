"""The one base of every configuration table: typed fields, ranges, per-field docs.

Each table of a scenario file (``[env]``, ``[search]``, ``[train]``, ``[reward]``) is a frozen
dataclass on :class:`ConfigBase`. A field is declared once, with its type, its default, its
allowed range (:func:`setting`) and a docstring on the line below it::

    edge_budget: int = setting(200_000, gt=0)
    \"\"\"env frames a learner may spend on one edge\"\"\"

From that one declaration come the checks (:meth:`ConfigBase.from_dict`: unknown keys with a
"did you mean", types, ranges, finite numbers, every message naming where the value came
from) and the generated reference (:func:`field_docs`, :meth:`ConfigBase.reference_rows`).

A leaf module: it imports nothing of the project, so every layer may build on it.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import math
import textwrap
import types
import typing
from dataclasses import MISSING, dataclass, fields
from functools import lru_cache
from typing import Any, ClassVar, Mapping, TypeVar

__all__ = ["ConfigError", "ConfigBase", "setting", "check_value", "field_docs", "did_you_mean",
           "type_name"]

C = TypeVar("C", bound="ConfigBase")


class ConfigError(ValueError):
    """A configuration value is malformed; the message names where it came from and the key.

    ``where`` is the file and table (``"runs.toml: [search]"``), ``key`` the field; either may
    be missing when the config is built in code.
    """

    def __init__(self, problem: str, key: str | None = None, where: str | None = None,
                 owner: str | None = None) -> None:
        self.problem, self.key, self.where, self.owner = problem, key, where, owner
        if where:
            loc = f"{where}.{key}" if key and where.endswith("]") else \
                (f"{where}: {key}" if key else where)
            text = f"{loc}: {problem}"
        elif key:
            text = f"{owner}.{key} {problem}" if owner else f"{key}: {problem}"
        else:
            text = problem
        super().__init__(text)

    def located(self, where: str) -> "ConfigError":
        """The same error, placed in ``where`` (kept when it already names a place)."""
        return self if self.where else ConfigError(self.problem, self.key, where)


def setting(default: Any = MISSING, *, default_factory: Any = MISSING, gt: float | None = None,
            ge: float | None = None, lt: float | None = None, le: float | None = None,
            choices: tuple[Any, ...] | None = None, kinds: tuple[str, ...] | None = None,
            infinite: bool = False) -> Any:
    """A dataclass field with its allowed values (checked in ``__post_init__`` and documented).

    :param gt, ge, lt, le: bounds of a number (of each element of a tuple).
    :param choices: the allowed values of a string (of each element of a tuple).
    :param kinds: ``[env]`` only: the world kinds the key belongs to.
    :param infinite: accept ``inf`` (NaN is never accepted).
    """
    meta = {k: v for k, v in dict(gt=gt, ge=ge, lt=lt, le=le, choices=choices,
                                  kinds=kinds).items() if v is not None}
    if infinite:
        meta["infinite"] = True
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def did_you_mean(word: str, known: list[str]) -> str:
    """``"; did you mean 'lr'?"`` for the closest known word, or ``""``."""
    close = difflib.get_close_matches(word, known, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def type_name(hint: Any) -> str:
    """A field type as the reference writes it (``int``, ``list of float``, ``float or none``)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_name(a) for a in typing.get_args(hint))
    if hint is type(None):
        return "none"
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {type_name(args[0])}"
        return "[" + ", ".join(type_name(a) for a in args) + "]"
    if isinstance(hint, type) and issubclass(hint, ConfigBase):
        return "table"
    return {bool: "bool", int: "int", float: "float", str: "string"}.get(hint, str(hint))


def check_value(name: str, hint: Any, value: Any, where: str | None = None) -> Any:
    """``value`` as the field type ``hint`` (ints to floats, lists to tuples, tables to configs).

    :raises ConfigError: naming ``name`` (and ``where``) when ``value`` does not fit.
    """
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        for a in options:
            try:
                return check_value(name, a, value, where)
            except ConfigError:
                if len(options) == 1:
                    raise
        raise ConfigError(f"expected {type_name(hint)}, got {value!r}", name, where)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"expected a {type_name(hint)}, got {value!r}", name, where)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(check_value(name, args[0], v, where) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"expected {type_name(hint)} ({len(args)} entries), got {value!r}",
                              name, where)
        return tuple(check_value(name, a, v, where) for a, v in zip(args, value))
    if isinstance(hint, type) and issubclass(hint, ConfigBase):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"expected a table, got {value!r}", name, where)
        return hint.from_dict(value, _sub_path(where, name) if where else name)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", name, where)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}", name, where)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"expected a number, got {value!r}", name, where)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", name, where)
        return value
    raise TypeError(f"unsupported config field type {hint!r} for '{name}'")  # pragma: no cover


def _bounds_text(meta: Mapping[str, Any]) -> str:
    """``"> 0"``, ``"in [0, 1)"``, ``"one of a, b"`` or ``""``."""
    if "choices" in meta:
        return "one of " + ", ".join(str(c) for c in meta["choices"])
    lo = ("(", meta["gt"]) if "gt" in meta else ("[", meta["ge"]) if "ge" in meta else None
    hi = (")", meta["lt"]) if "lt" in meta else ("]", meta["le"]) if "le" in meta else None
    if lo and hi:
        return f"in {lo[0]}{lo[1]:g}, {hi[1]:g}{hi[0]}"
    if lo:
        return f"{'>' if lo[0] == '(' else '>='} {lo[1]:g}"
    if hi:
        return f"{'<' if hi[0] == ')' else '<='} {hi[1]:g}"
    return ""


def _in_range(v: Any, meta: Mapping[str, Any]) -> bool:
    if "choices" in meta:
        return v in meta["choices"]
    if isinstance(v, float) and (math.isnan(v) or (math.isinf(v) and not meta.get("infinite"))):
        return False
    return not (("gt" in meta and not v > meta["gt"]) or ("ge" in meta and not v >= meta["ge"])
                or ("lt" in meta and not v < meta["lt"]) or ("le" in meta and not v <= meta["le"]))


def _problem(v: Any, meta: Mapping[str, Any]) -> str | None:
    """Why ``v`` (a number, a string, or a tuple of them) breaks ``meta``'s range, or None."""
    if isinstance(v, tuple):
        return next((p for p in (_problem(x, meta) for x in v) if p), None)
    for x in (v,):
        if isinstance(x, ConfigBase) or x is None or isinstance(x, bool):
            continue
        if not _in_range(x, meta):
            want = _bounds_text(meta) or "finite"
            if isinstance(x, float) and not math.isfinite(x) and want != "finite":
                want = f"finite and {want}"
            return f"must be {want}, got {x!r}"
    return None


@lru_cache(maxsize=None)
def _class_docs(cls: type) -> dict[str, str]:
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs: dict[str, str] = {}
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and \
                isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant) and \
                isinstance(b.value.value, str):
            docs[a.target.id] = " ".join(b.value.value.split())
    return docs


def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal below it), over the class and its bases."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        out.update(_class_docs(klass))
    return out


@dataclass(frozen=True)
class ConfigBase:
    """Shared ``from_dict`` / ``to_dict`` / ``preset`` / range checks of the config tables."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    """named base values (``preset = "..."`` in the table); empty: the table has no presets"""
    DEFAULT_PRESET: ClassVar[str] = ""
    RENAMED: ClassVar[dict[str, str]] = {}
    """old key -> where its value goes now (said in the unknown-key message)"""

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, list):  # built in code with a list: store the tuple the type says
                v = check_value(f.name, hints[f.name], v)
                object.__setattr__(self, f.name, v)
            problem = _problem(v, f.metadata)
            if problem:
                raise ConfigError(problem, f.name, owner=type(self).__name__)

    @classmethod
    def preset(cls: type[C], name: str, **overrides: Any) -> C:
        """The named preset, with ``overrides`` applied (checked like :meth:`from_dict`)."""
        return cls.from_dict({"preset": name, **overrides}, path=f"{cls.__name__}.preset")

    @classmethod
    def from_dict(cls: type[C], d: Mapping[str, Any], path: str | None = None,
                  base: C | None = None) -> C:
        """Build a config from a mapping (e.g. a TOML table), checking every value.

        With presets, the optional key ``preset`` picks the base values (default: the class's
        default preset); ``base`` (a config) gives them otherwise. Every other key overrides one
        field. Unknown keys (with a "did you mean"), missing required keys, wrongly typed
        values and values out of range raise :class:`ConfigError` naming ``path`` and the key.
        """
        path = path or cls.__name__
        if not isinstance(d, Mapping):
            raise ConfigError(f"expected a table of settings, got {type(d).__name__}", None, path)
        d = dict(d)
        values: dict[str, Any] = {}
        if cls.PRESETS:
            name = d.pop("preset", cls.DEFAULT_PRESET)
            if not isinstance(name, str) or name not in cls.PRESETS:
                raise ConfigError(f"unknown preset {name!r}; choose one of "
                                  f"{sorted(cls.PRESETS)}", "preset", path)
            values.update(cls.PRESETS[name])
        elif base is not None:
            values.update({f.name: getattr(base, f.name) for f in fields(base)})
        hints = _hints(cls)
        known = [f.name for f in fields(cls)]
        for key in d:
            if key not in known:
                moved = cls.RENAMED.get(key)
                hint = f"; it is now {moved}" if moved else did_you_mean(key, known)
                raise ConfigError(f"unknown key {key!r}{hint} (known: "
                                  f"{', '.join((['preset'] if cls.PRESETS else []) + known)})",
                                  None, path)
        missing = [f.name for f in fields(cls) if f.default is MISSING and
                   f.default_factory is MISSING and f.name not in d and f.name not in values]
        if missing:
            raise ConfigError("missing (required)", missing[0], path)
        for key, v in d.items():
            default = values.get(key, _default(cls, key))
            if isinstance(default, ConfigBase) and isinstance(v, Mapping):
                values[key] = type(default).from_dict(v, _sub_path(path, key), base=default)
            else:
                values[key] = check_value(key, hints[key], v, path)
        try:
            return cls(**values)
        except ConfigError as e:
            raise e.located(path) from None

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python values (tuples as lists, ``None`` fields left out: TOML has no null).

        ``from_dict(to_dict())`` gives back an equal config.
        """
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = _plain(v)
        return out

    def replace(self: C, **changes: Any) -> C:
        """A copy with some fields changed (checked like the constructor)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def reference_rows(cls, instance: "ConfigBase | None" = None) -> list[tuple[str, ...]]:
        """``(key, type, default, allowed, meaning)`` per field, for the generated reference.

        Defaults are ``instance``'s values (else the default preset's, else the class's).
        """
        if instance is None:
            instance = cls.preset(cls.DEFAULT_PRESET) if cls.PRESETS else _defaults(cls)
        hints, docs = _hints(cls), field_docs(cls)
        rows = []
        for f in fields(cls):
            v = getattr(instance, f.name) if instance is not None else _default(cls, f.name)
            if isinstance(v, ConfigBase):
                default = "see below"
            elif instance is None and f.default is MISSING and f.default_factory is MISSING:
                default = "required"
            else:
                default = _toml(v)
            allowed = _bounds_text(f.metadata)
            if "kinds" in f.metadata:
                allowed = (allowed + "; " if allowed else "") + "kind " + \
                    " or ".join(f.metadata["kinds"])
            rows.append((f.name, type_name(hints[f.name]), default, allowed,
                         docs.get(f.name, "")))
        return rows


def _sub_path(path: str, key: str) -> str:
    """``"f.toml: [search]"`` + ``"refinement"`` -> ``"f.toml: [search.refinement]"``."""
    return f"{path[:-1]}.{key}]" if path.endswith("]") else f"{path}.{key}"


def _default(cls: type, name: str) -> Any:
    for f in fields(cls):
        if f.name == name:
            if f.default is not MISSING:
                return f.default
            if f.default_factory is not MISSING:
                return f.default_factory()
    return None


def _defaults(cls: type[C]) -> C | None:
    try:
        return cls()
    except TypeError:  # required fields: no default instance
        return None


@lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _plain(v: Any) -> Any:
    if isinstance(v, ConfigBase):
        return v.to_dict()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _toml(v: Any) -> str:
    """A value as TOML writes it (``true``, ``"fast"``, ``[64, 64]``; ``none`` for None)."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, int):
        return f"{v:_}" if abs(v) >= 10_000 else str(v)
    return repr(v)
