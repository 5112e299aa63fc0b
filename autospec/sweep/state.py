"""The sweep's state on disk: ``sweep.json`` (every trial's record and history, the sessions,
the scenarios' fingerprints), its lock, and the tables written beside it."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from autospec.io import LockedError, atomic_write_json, atomic_write_text, exclusive_lock, read_json
from autospec.sweep.plan import (ScenarioRef, SweepError, SweepExistsError, SweepLockedError,
                                 trial_id)
from autospec.sweep.summary import (SUMMARY_COLUMNS, TRIAL_COLUMNS, csv_text, summarize,
                                    summary_markdown)
from autospec.sweep.trial import finished_result, result_summary

__all__ = ["STATE_FILE", "LOCK_FILE", "STATE_VERSION", "TrialRecord", "SweepOutcome",
           "SweepState", "sweep_lock", "open_state", "check_fingerprints", "now"]

STATE_FILE = "sweep.json"
LOCK_FILE = ".sweep.lock"
STATE_VERSION = 1


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")



@dataclass
class TrialRecord:
    """One trial's state in ``sweep.json`` (and its row in ``trials.csv``)."""

    scenario: str
    variant: str
    seed: int
    status: str = "pending"
    """pending | running | done | failed"""
    attempts: int = 0
    """attempts charged to this trial over all sessions (uncharged isolation re-runs excluded)"""
    reused: bool = False
    """finished in an earlier session (or before the sweep) and not run again"""
    success_probability: float | None = None
    success_ci95: list[float] | None = None
    env_steps: int | None = None
    wall_time_s: float | None = None
    """the run's own ``wall_time_s`` (result.json)"""
    trial_wall_s: float | None = None
    """seconds the worker spent on the last attempt (parse + run + writes)"""
    error: str = ""
    """the last attempt's error, if any"""
    history: list[dict[str, Any]] = field(default_factory=list)
    """one entry per attempt or event: outcome, error, traceback, worker, times"""

    @property
    def id(self) -> str:
        return trial_id(self.scenario, self.variant, self.seed)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "scenario": self.scenario, "variant": self.variant,
                "seed": self.seed, "dir": self.id, "status": self.status,
                "attempts": self.attempts, "reused": self.reused,
                "success_probability": self.success_probability,
                "success_ci95": self.success_ci95, "env_steps": self.env_steps,
                "wall_time_s": self.wall_time_s, "trial_wall_s": self.trial_wall_s,
                "error": self.error, "history": self.history}

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> TrialRecord:
        return TrialRecord(
            d["scenario"], d["variant"], int(d["seed"]), d.get("status", "pending"),
            int(d.get("attempts", 0)), bool(d.get("reused", False)),
            d.get("success_probability"), d.get("success_ci95"), d.get("env_steps"),
            d.get("wall_time_s"), d.get("trial_wall_s"), d.get("error", ""),
            list(d.get("history", [])))

    def set_result(self, summary: Mapping[str, Any]) -> None:
        self.success_probability = summary["success_probability"]
        self.success_ci95 = list(summary["success_ci95"])
        self.env_steps = summary["env_steps"]
        self.wall_time_s = summary["wall_time_s"]

    def row(self) -> dict[str, Any]:
        lo, hi = self.success_ci95 if self.success_ci95 else (None, None)
        return {"scenario": self.scenario, "variant": self.variant, "seed": self.seed,
                "status": self.status, "attempts": self.attempts,
                "success_probability": self.success_probability, "ci95_lo": lo, "ci95_hi": hi,
                "env_steps": self.env_steps, "wall_time_s": self.wall_time_s,
                "error": self.error, "run_dir": self.id}


@contextlib.contextmanager
def sweep_lock(out: Path) -> Iterator[None]:
    """The sweep's exclusive lock on ``OUT/.sweep.lock`` (released when the process dies)."""
    try:
        with exclusive_lock(out / LOCK_FILE, f"sweep folder {out}"):
            yield
    except LockedError as e:
        holder = e.holder or "unknown process"
        raise SweepLockedError(f"another sweep is writing to {out} ({holder}); wait for it or "
                               f"use another --out") from None


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` returns."""

    out_dir: Path
    trials: list[TrialRecord]
    """every trial of ``OUT`` (this plan's, and those of earlier sessions)"""
    summary: list[dict[str, Any]]
    """:func:`summarize` of ``trials``"""
    plots: dict[str, list[Path]]
    """``{scenario: [png, ...]}``"""
    warnings: list[str]

    @property
    def ok(self) -> bool:
        """Every trial is done."""
        return all(t.status == "done" for t in self.trials)

    @property
    def failed(self) -> list[TrialRecord]:
        return [t for t in self.trials if t.status == "failed"]


class SweepState:
    """The sweep's state on disk: ``sweep.json`` plus the CSV / Markdown aggregates."""

    def __init__(self, out: Path, data: dict[str, Any], records: dict[str, TrialRecord]) -> None:
        self.out = out
        self.data = data
        self.records = records

    @property
    def session(self) -> dict[str, Any]:
        return self.data["sessions"][-1]

    def save(self) -> None:
        self.data["updated"] = now()
        self.data["trials"] = [r.to_dict() for r in self.records.values()]
        atomic_write_json(self.out / STATE_FILE, self.data)
        recs = list(self.records.values())
        atomic_write_text(self.out / "trials.csv", csv_text([r.row() for r in recs], TRIAL_COLUMNS))
        rows = summarize(recs)
        atomic_write_text(self.out / "summary.csv", csv_text(rows, SUMMARY_COLUMNS))
        atomic_write_text(self.out / "summary.md", summary_markdown(rows))


def open_state(out: Path, refs: Sequence[ScenarioRef], variants: Sequence[str],
                seeds: Sequence[int], resume: bool, session: dict[str, Any],
                log: Callable[[str], None]) -> SweepState:
    planned = [TrialRecord(ref.name, v, s) for ref in refs for v in variants for s in seeds]
    state_path = out / STATE_FILE
    if not resume:
        if state_path.exists():
            raise SweepExistsError(f"{out} already holds a sweep ({STATE_FILE}); pass --resume "
                                   f"to continue it or choose another --out")
        taken = [r.id for r in planned if (out / r.id).is_dir() and any((out / r.id).iterdir())]
        if taken:
            raise SweepExistsError(f"{out} already holds trial folder(s) {taken[:3]}"
                                   f"{' ...' if len(taken) > 3 else ''}; pass --resume to keep "
                                   f"finished ones and run the rest, or choose another --out")
    records: dict[str, TrialRecord] = {}
    data: dict[str, Any] = {"version": STATE_VERSION, "created": now(), "sessions": [],
                            "warnings": []}
    if resume and state_path.exists():
        try:
            old = read_json(state_path)
            if not isinstance(old, dict) or old.get("version") != STATE_VERSION:
                raise ValueError(f"unknown state version {old.get('version')!r}")
            for d in old.get("trials", []):
                rec = TrialRecord.from_dict(d)
                records[rec.id] = rec
            data.update({k: old[k] for k in ("created", "sessions", "warnings", "fingerprints")
                         if k in old})
        except (ValueError, KeyError, TypeError) as e:
            raise SweepError(f"{state_path} cannot be read as a sweep state ({e}); move it "
                             f"away to start the sweep afresh (finished trials are kept)") from None
    for rec in planned:
        records.setdefault(rec.id, rec)
    data["sessions"].append(session)
    state = SweepState(out, data, records)
    # Reconcile with the run folders: result.json is the truth about what has finished.
    for rec in records.values():
        done = finished_result(out / rec.id, rec.scenario, rec.variant, rec.seed)
        if done is not None:
            if rec.status != "done":
                rec.history.append({"outcome": "found_finished", "time": now()})
            rec.status, rec.reused, rec.error = "done", True, ""
            rec.set_result(result_summary(done))
            continue
        if rec.status == "running":
            rec.attempts += 1
            rec.error = "interrupted: the sweep stopped while this attempt ran"
            rec.history.append({"attempt": rec.attempts, "outcome": "interrupted",
                                "error": rec.error, "time": now()})
            log(f"{rec.id}: its last attempt was interrupted; running it again")
        elif rec.status == "done":  # its result.json went missing or became invalid
            rec.history.append({"outcome": "result_missing", "time": now()})
            log(f"{rec.id}: marked done but has no valid result.json; running it again")
        rec.status = "pending"
    return state


def check_fingerprints(state: SweepState, refs: Sequence[ScenarioRef]) -> None:
    """Refuse a resume whose scenarios differ from the ones the sweep ran; record the
    fingerprints of new ones."""
    from autospec.fingerprint import fingerprint_diff, scenario_fingerprint

    saved = state.data.setdefault("fingerprints", {})
    problems = []
    for ref in refs:
        now = scenario_fingerprint(ref.load(seed=0))
        if ref.name in saved:
            diff = fingerprint_diff(saved[ref.name], now)
            if diff:
                problems.append(f"scenario {ref.name} ({ref.source}): " + "; ".join(diff[:12]))
        else:
            saved[ref.name] = now
    if problems:
        raise SweepError(f"{state.out} holds a sweep of other scenarios; it cannot be resumed "
                         f"with these: " + " | ".join(problems))
