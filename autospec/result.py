"""The result of one run (``result.json``), as one typed, versioned record.

:class:`RunResult` is what :func:`autospec.run.run_scenario` returns and writes, and what the
sweep, the plots and the printed summary read back (:meth:`RunResult.load`). The JSON form
(:meth:`RunResult.to_json`) is flat and stamped ``"schema": 1`` (:data:`SCHEMA`); files
without a stamp (written before it) are read as the same schema. Keys that another producer
adds (the monolithic baseline's ``training`` and ``policy``) are kept in :attr:`RunResult.extra`
and written back as they were.

Schema 1:

* ``scenario`` (str), ``seed`` (int): what ran; ``refine`` (bool): AutoSpec or DiRL;
  ``variant`` (str or null): ``"monolithic"`` for the baseline, else null;
* ``success_probability`` (float in [0, 1]) and ``success_ci95`` ([lo, hi], Wilson): the
  composed policy's end-to-end success on the original specification;
* ``env_steps`` (int): every env step of training and evaluation the result rests on, over all
  sessions of the run; ``reload_eval_steps`` (int): steps spent re-evaluating reloaded
  checkpoints on resumes (not in ``env_steps``); ``wall_time_s`` (float): seconds over all
  sessions; ``sessions`` (int): processes that worked on the run;
* ``path`` (list of vertices or null), ``path_probability_estimate`` (float): the chosen path
  and the product of its edges' estimates; ``candidates`` (list of ``{"path", "refined",
  "success_probability"}``): every complete path the search offered, judged end to end (the
  best is ``path``);
* ``edges``, ``refinements`` (lists of records), ``soundness``, ``final_evaluation``
  (objects): the search's account (see ``autospec.search`` and ``autospec.refine``);
* ``retrained_checkpoints`` (list of ``{"file", "reason"}``): checkpoints found broken on a
  resume and learned again;
* ``search``, ``train`` (objects): the configuration the run used.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autospec.io import atomic_write_json, read_json

__all__ = ["SCHEMA", "RunResult", "ResultError"]

SCHEMA = 1
"""version of the result schema this code writes (``"schema"`` in result.json)"""


class ResultError(ValueError):
    """A result.json that is not a result of this schema; the message names the file and key."""


def _number(d: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or \
            (kind is int and not float(v).is_integer()) or not math.isfinite(float(v)):
        raise ResultError(f"{where}: {key} must be {'an integer' if kind is int else 'a number'}, "
                          f"got {v!r}")
    return kind(v)


@dataclass
class RunResult:
    """One run's result (the fields are the schema in the module docstring).

    For code written against the plain dict, ``result["key"]``, ``result.get("key")`` and
    ``"key" in result`` read :meth:`to_json`'s keys.
    """

    scenario: str
    seed: int
    success_probability: float
    success_ci95: tuple[float, float]
    env_steps: int
    wall_time_s: float
    refine: bool = False
    variant: str | None = None
    reload_eval_steps: int = 0
    sessions: int = 1
    retrained_checkpoints: list[dict[str, str]] = field(default_factory=list)
    path: list[str] | None = None
    path_probability_estimate: float = 0.0
    candidates: list[dict[str, Any]] = field(default_factory=list)
    edges: list[dict[str, Any]] = field(default_factory=list)
    refinements: list[dict[str, Any]] = field(default_factory=list)
    soundness: dict[str, Any] | None = None
    final_evaluation: dict[str, Any] | None = None
    search: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    """keys of other producers, kept as they are"""

    # ------------------------------------------------------------------------ JSON
    def to_json(self) -> dict[str, Any]:
        """The JSON form: ``{"schema": 1, <fields>..., <extra>...}``."""
        d: dict[str, Any] = {"schema": SCHEMA}
        for f in dataclasses.fields(self):
            if f.name != "extra":
                d[f.name] = getattr(self, f.name)
        d["success_ci95"] = list(self.success_ci95)
        d.update(self.extra)
        return d

    @classmethod
    def from_json(cls, d: Any, where: str = "result") -> RunResult:
        """Read the JSON form (``where``: the file, for messages).

        :raises ResultError: not an object, another schema, a contract key missing or of the
            wrong type.
        """
        if not isinstance(d, Mapping):
            raise ResultError(f"{where}: not a JSON object")
        schema = d.get("schema", SCHEMA)
        if schema != SCHEMA:
            raise ResultError(f"{where}: result schema {schema!r}; this version reads schema "
                              f"{SCHEMA}")
        missing = [k for k in ("scenario", "seed", "success_probability", "success_ci95",
                               "env_steps", "wall_time_s") if k not in d]
        if missing:
            raise ResultError(f"{where}: missing key(s) {missing}")
        if not isinstance(d["scenario"], str):
            raise ResultError(f"{where}: scenario must be a string, got {d['scenario']!r}")
        p = _number(d, "success_probability", float, where)
        if not 0.0 <= p <= 1.0:
            raise ResultError(f"{where}: success_probability must lie in [0, 1], got {p}")
        ci = d["success_ci95"]
        if not isinstance(ci, (list, tuple)) or len(ci) != 2:
            raise ResultError(f"{where}: success_ci95 must be [lo, hi], got {ci!r}")
        lo, hi = (_number({"success_ci95": x}, "success_ci95", float, where) for x in ci)
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        kwargs = {k: v for k, v in d.items() if k in names}
        kwargs.update(seed=_number(d, "seed", int, where), success_probability=p,
                      success_ci95=(lo, hi), env_steps=_number(d, "env_steps", int, where),
                      wall_time_s=_number(d, "wall_time_s", float, where))
        extra = {k: v for k, v in d.items() if k not in names and k != "schema"}
        return cls(**kwargs, extra=extra)

    def save(self, path: str | os.PathLike) -> None:
        """Write :meth:`to_json` to ``path``, atomically."""
        atomic_write_json(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike) -> RunResult:
        """Read a result.json.

        :raises FileNotFoundError: there is none.
        :raises ResultError: it is not valid JSON or not a result (the message names it).
        """
        try:
            data = read_json(path)
        except ValueError as e:
            raise ResultError(f"{path}: not valid JSON ({e})") from None
        return cls.from_json(data, str(Path(path)))

    # --------------------------------------------------- the dict view, for old callers
    def __getitem__(self, key: str) -> Any:
        return self.to_json()[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.to_json().get(key, default)

    def __contains__(self, key: object) -> bool:
        return key in self.to_json()

    def keys(self) -> Iterator[str]:
        return iter(self.to_json())
