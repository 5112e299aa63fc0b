"""SpectRL specifications as an immutable AST.

Grammar (SpectRL, Jothimurugan et al. 2019)::

    phi ::= achieve b | phi ensuring b | phi1 ; phi2 | phi1 or phi2

Predicates ``b`` are :class:`~autospec.specs.regions.Region` values (so ``&``, ``|``, ``!``
on predicates are region intersection, union and complement).

Semantics (on a finite trajectory ``s_0 .. s_T``; the DiRL reading). A *segment*
``s_j .. s_k`` satisfies

* ``achieve b``            iff ``s_k`` is in ``b`` (the segment ends where ``b`` is reached);
* ``phi ensuring b``       iff the segment satisfies ``phi`` and every ``s_t``, ``j <= t <= k``,
  is in ``b``;
* ``phi1 ; phi2``          iff for some ``j <= i <= k``, ``s_j..s_i`` satisfies ``phi1`` and
  ``s_i..s_k`` satisfies ``phi2`` (the hand-over state ``s_i`` is shared);
* ``phi1 or phi2``         iff either does.

A trajectory satisfies ``phi`` iff some prefix ``s_0..s_k`` does: once the task is achieved,
later states do not matter, and ``ensuring`` constrains the states up to that point. This is
exactly what the abstract graph (``compile_graph``) checks, path by path. The quantitative
semantics replaces "in b" by the robustness of ``b``, "and" by min and "some" by max; its value
is positive iff the trajectory satisfies the specification.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

from .errors import SpecError
from .regions import Region

__all__ = ["Spec", "Achieve", "Ensuring", "Seq", "Choose", "ev", "alw", "seq", "choose"]


class Spec:
    """Base class of specification nodes (frozen dataclasses)."""

    def predicates(self) -> Iterator[Region]:
        """Every predicate region in the spec, in reading order."""
        raise NotImplementedError

    def check_state_dim(self, state_dim: int) -> None:
        """Raise :class:`SpecError` if some predicate needs more than ``state_dim`` dims."""
        for r in self.predicates():
            r.check_state_dim(state_dim, where=f"in spec {self}")

    def __str__(self) -> str:
        from .text import to_text

        try:
            return to_text(self)
        except SpecError:
            return repr(self)


def _check_region(value: object, what: str) -> Region:
    if not isinstance(value, Region):
        raise SpecError(f"{what} needs a Region, got {type(value).__name__}")
    return value


def _check_spec(value: object, what: str) -> Spec:
    if not isinstance(value, Spec):
        raise SpecError(f"{what} needs a Spec, got {type(value).__name__}")
    return value


@dataclass(frozen=True)
class Achieve(Spec):
    """``achieve b``: reach a state in ``b``."""

    target: Region

    def __post_init__(self) -> None:
        _check_region(self.target, "achieve")

    def predicates(self) -> Iterator[Region]:
        yield self.target


@dataclass(frozen=True)
class Ensuring(Spec):
    """``phi ensuring b``: satisfy ``phi`` while every state stays in ``b``."""

    spec: Spec
    constraint: Region

    def __post_init__(self) -> None:
        _check_spec(self.spec, "ensuring")
        _check_region(self.constraint, "ensuring")

    def predicates(self) -> Iterator[Region]:
        yield from self.spec.predicates()
        yield self.constraint


@dataclass(frozen=True)
class Seq(Spec):
    """``phi1 ; phi2``: satisfy ``phi1``, then ``phi2`` from where ``phi1`` ended."""

    first: Spec
    second: Spec

    def __post_init__(self) -> None:
        _check_spec(self.first, "';' (left side)")
        _check_spec(self.second, "';' (right side)")

    def predicates(self) -> Iterator[Region]:
        yield from self.first.predicates()
        yield from self.second.predicates()


@dataclass(frozen=True)
class Choose(Spec):
    """``phi1 or phi2``: satisfy either."""

    left: Spec
    right: Spec

    def __post_init__(self) -> None:
        _check_spec(self.left, "'or' (left side)")
        _check_spec(self.right, "'or' (right side)")

    def predicates(self) -> Iterator[Region]:
        yield from self.left.predicates()
        yield from self.right.predicates()


def ev(target: Region) -> Achieve:
    """``achieve target``."""
    return Achieve(target)


def alw(spec: Spec, constraint: Region) -> Ensuring:
    """``spec ensuring constraint``."""
    return Ensuring(spec, constraint)


def seq(*specs: Spec) -> Spec:
    """``specs[0]; specs[1]; ...`` (left-associative)."""
    if not specs:
        raise SpecError("seq() needs at least one specification")
    out = specs[0]
    for s in specs[1:]:
        out = Seq(out, s)
    return _check_spec(out, "seq")


def choose(*specs: Spec) -> Spec:
    """``specs[0] or specs[1] or ...`` (left-associative)."""
    if not specs:
        raise SpecError("choose() needs at least one specification")
    out = specs[0]
    for s in specs[1:]:
        out = Choose(out, s)
    return _check_spec(out, "choose")
