"""What a sweep is asked to run: seeds, variants, scenarios, trial names, the fault hook, and
the sweep's errors."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["VARIANTS", "FAULT_ENV", "FAULT_EXIT_CODE", "SweepError", "SweepExistsError",
           "SweepLockedError", "InjectedFault", "Fault", "ScenarioRef", "parse_seeds",
           "parse_variants", "parse_faults", "resolve_scenario", "trial_id"]

VARIANTS: tuple[str, ...] = ("autospec", "dirl", "monolithic")
"""Trial variants: AutoSpec (refinement on), DiRL (refinement off), the monolithic baseline."""

FAULT_ENV = "AUTOSPEC_SWEEP_FAULT"
"""Environment variable of the fault-injection test hook (see :mod:`autospec.sweep`)."""

FAULT_EXIT_CODE = 17
"""Exit code of a process that an ``exit`` fault kills."""


class SweepError(RuntimeError):
    """A sweep cannot start or go on (bad arguments, missing Ray, an unusable ``OUT``)."""


class SweepExistsError(SweepError):
    """``OUT`` already holds a sweep (or one of its trial folders) and ``resume`` is off."""


class SweepLockedError(SweepError):
    """Another sweep is writing to the same ``OUT`` right now."""


class InjectedFault(RuntimeError):
    """Raised inside a trial by a ``raise`` fault of :data:`FAULT_ENV` (tests only)."""


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-4"``, ``"0,2,5"`` or mixes such as ``"0-2,7,10-11"``.

    Ranges are inclusive; seeds are non-negative; repeats are dropped (first one kept).

    :raises ValueError: on an empty or malformed item or a reversed range.
    """
    seeds: list[int] = []
    if not text.strip():
        raise ValueError("no seeds given (expected e.g. '0-4' or '0,2,5')")
    for item in text.split(","):
        item = item.strip()
        try:
            if "-" in item:
                lo_s, hi_s = item.split("-")
                lo, hi = int(lo_s), int(hi_s)
                if lo > hi:
                    raise ValueError(f"seed range {item!r} runs backwards")
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(item))
        except ValueError as e:
            if "backwards" in str(e):
                raise
            raise ValueError(f"bad seed item {item!r} in {text!r}: expected N or N-M with "
                             f"non-negative integers (e.g. '0-4' or '0,2,5')") from None
    return list(dict.fromkeys(seeds))


def parse_variants(text: str | Sequence[str]) -> list[str]:
    """Variants from ``"autospec,dirl,monolithic"`` (or a list); repeats are dropped.

    :raises ValueError: on an unknown name.
    """
    items = [v.strip() for v in (text.split(",") if isinstance(text, str) else text)]
    items = [v for v in items if v]
    if not items:
        raise ValueError(f"no variants given; choose from {list(VARIANTS)}")
    unknown = [v for v in items if v not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    return list(dict.fromkeys(items))


@dataclass(frozen=True)
class Fault:
    mode: str
    attempts: frozenset[int] | None  # None: every attempt


def parse_faults(text: str) -> dict[str, Fault]:
    """The :data:`FAULT_ENV` test hook: ``{trial_id: fault}`` (see the module docstring).

    :raises SweepError: on a malformed entry.
    """
    faults: dict[str, Fault] = {}
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        mode, sep, rest = item.partition(":")
        trial, _, when = rest.partition("@")
        if not sep or mode not in ("raise", "exit") or not trial:
            raise SweepError(f"{FAULT_ENV}: bad entry {item!r}; expected MODE:TRIAL[@N] with "
                             f"MODE raise|exit, e.g. raise:tiny/autospec-seed0@1")
        attempts = None
        if when:
            try:
                attempts = frozenset(int(n) for n in when.split("+"))
            except ValueError:
                raise SweepError(f"{FAULT_ENV}: bad attempt list {when!r} in {item!r}; "
                                 f"expected N or N+M") from None
        faults[trial] = Fault(mode, attempts)
    return faults


@dataclass(frozen=True)
class ScenarioRef:
    """A scenario as a trial receives it: the file's text, rebuilt inside the worker."""

    name: str
    """``Scenario.name``: the folder ``OUT/<name>/``"""
    source: str
    """the file path (or ``<default scenario>``), for messages"""
    text: str
    """the TOML text"""
    default_name: str
    """the name used when the file has no ``name`` key"""
    learner: str | None = None
    """the edge learner that overrides the file's ``[train] learner`` (``--learner``)"""

    def load(self, seed: int = 0) -> Any:
        """Parse into a :class:`~autospec.scenario.Scenario` (``seed``: the instance seed)."""
        from autospec.scenario import parse_scenario

        return parse_scenario(self.text, self.source, default_name=self.default_name, seed=seed,
                              learner=self.learner)


def resolve_scenario(name_or_path: str, learner: str | None = None) -> ScenarioRef:
    """Read a scenario (a file path, a shipped name, or ``default``) and check that it parses.

    :raises autospec.specs.SpecError: when it does not exist or does not parse.
    :raises SweepError: when its name cannot be a folder name.
    """
    from autospec.scenario import find_scenario, generated_scenario_text

    generated = generated_scenario_text(name_or_path)
    if generated is not None:
        ref = ScenarioRef("", name_or_path, generated, "generated", learner)
    else:
        path = find_scenario(name_or_path).resolve()
        ref = ScenarioRef("", str(path), path.read_text(), path.stem, learner)
    name = ref.load(seed=0).name
    if not name or name in (".", "..") or "/" in name or "\\" in name or name == "plots":
        raise SweepError(f"{ref.source}: scenario name {name!r} cannot name a folder of the sweep")
    return ScenarioRef(name, ref.source, ref.text, ref.default_name, learner)


def trial_id(scenario: str, variant: str, seed: int) -> str:
    """``scenario/variant-seedN``: the trial's name and its folder under ``OUT``."""
    return f"{scenario}/{variant}-seed{seed}"
