"""Experiment tracking through TorchRL's loggers (CSV by default, Weights & Biases, or none).

W&B runs offline unless the user configured otherwise (``WANDB_MODE`` / ``wandb login``):
nothing here needs a network. Metric names, the same for every logger:

* ``edge/<source>-><target>/success_rate`` (and ``window_success_rate``): the edge's training
  curve, one point per collected batch; ``…/success_probability``, ``…/train_steps``: its
  evaluation once learned;
* ``search/env_steps``, ``search/edges``; ``monolithic/…`` (the baseline's curve);
* ``refine/attempt``: every refinement attempt as it is decided (W&B: one ``wandb.Table`` of
  all attempts so far, :data:`ATTEMPT_COLUMNS`; CSV: ``logs/events.jsonl``), and
  ``refine/accepted``, the count of accepted ones;
* ``final/success_probability``; W&B only: ``figures/…``, the run's pictures.

Every metric's x axis is the run's env-step counter (the CSV step, W&B's ``env_step``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping

if TYPE_CHECKING:
    from autospec.scenario import Scenario
    from autospec.search import EdgeRecord

__all__ = ["Tracker", "make_tracker", "run_tracker", "edge_metrics", "attempt_row", "LOGGERS",
           "STEP_METRIC", "ATTEMPT_COLUMNS"]

LOGGERS = ("csv", "wandb", "none")

STEP_METRIC = "env_step"
"""the W&B metric every other metric is plotted against"""

ATTEMPT_COLUMNS = ("operator", "edge", "before", "after", "score", "accepted", "reason",
                   "baseline", "env_step")
"""columns of the W&B refinement table (``before``/``after``: the regions, as JSON)"""


def edge_metrics(rec: "EdgeRecord", end_step: int) -> list[tuple[str, float, int]]:
    """``(name, value, env_step)`` of one learned edge: its training curve placed on the run's
    env-step axis (it ended at ``end_step``, when the edge's evaluation did) and its
    evaluation."""
    prefix = f"edge/{rec.source}->{rec.target}"
    start = end_step - rec.env_steps
    out = [(f"{prefix}/{key}", point[key], start + int(point["env_steps"]))
           for point in rec.curve for key in ("success_rate", "window_success_rate")
           if point.get(key) is not None]
    return out + [(f"{prefix}/success_probability", rec.success_probability, end_step),
                  (f"{prefix}/train_steps", rec.train_steps, end_step)]


def attempt_row(attempt: Mapping[str, Any], step: int) -> list[Any]:
    """A refinement attempt (``RefinementAttempt.to_dict()``) as a row of
    :data:`ATTEMPT_COLUMNS`."""
    source, target = attempt["edge"]
    score = attempt.get("score")
    return [attempt["operator"], f"{source}->{target}",
            json.dumps(attempt.get("before", {}), default=str),
            json.dumps(attempt.get("after", {}), default=str),
            None if score is None else float(score), bool(attempt["accepted"]),
            str(attempt.get("reason", "")), float(attempt.get("baseline", 0.0)), int(step)]


class Tracker:
    """A thin facade over a TorchRL logger (or nothing)."""

    def __init__(self, logger: Any = None, kind: str = "none", out_dir: Path | None = None) -> None:
        self.logger = logger
        self.kind = kind
        self.out_dir = out_dir
        self._defined: set[str] = set()
        self._rows: dict[str, list[list[Any]]] = {}

    def _wandb_log(self, payload: dict[str, Any], step: int) -> None:
        """One W&B history row at env step ``step`` (each key plotted against it)."""
        run = self.logger.experiment
        if not self._defined:
            run.define_metric(STEP_METRIC)
        for key in payload:
            if key not in self._defined:
                run.define_metric(key, step_metric=STEP_METRIC)
                self._defined.add(key)
        run.log({**payload, STEP_METRIC: int(step)})

    def scalar(self, name: str, value: float, step: int) -> None:
        if self.logger is None:
            return
        if self.kind == "wandb":
            self._wandb_log({name: float(value)}, step)
        else:
            self.logger.log_scalar(name, float(value), step=int(step))

    def hparams(self, config: dict[str, Any]) -> None:
        if self.logger is None:
            return
        flat = {k: (json.dumps(v) if isinstance(v, (dict, list)) else v)
                for k, v in _flatten(config).items()}
        self.logger.log_hparams(flat)

    def event(self, name: str, payload: dict[str, Any], step: int) -> None:
        """A structured event: a refinement attempt (``refine/attempt``) becomes a row of a
        W&B table, any event a line of ``logs/events.jsonl`` beside the CSV files."""
        if self.logger is None:
            return
        if self.kind == "wandb":
            import wandb

            rows = self._rows.setdefault(name, [])
            if name == "refine/attempt":
                columns, row = list(ATTEMPT_COLUMNS), attempt_row(payload, step)
            else:
                columns, row = ["payload", STEP_METRIC], [json.dumps(payload, default=str), step]
            rows.append(row)
            accepted = ATTEMPT_COLUMNS.index("accepted")
            extra = {"refine/accepted": sum(r[accepted] for r in rows)} \
                if name == "refine/attempt" else {}
            # a table logged again replaces the shown one: log every row so far
            self._wandb_log({name: wandb.Table(columns=columns, data=[list(r) for r in rows]),
                             **extra}, step)
        elif self.out_dir is not None:
            path = self.out_dir / "logs" / "events.jsonl"
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("a") as f:
                f.write(json.dumps({"name": name, "step": int(step), "payload": payload},
                                   default=str) + "\n")

    def images(self, paths: Mapping[str, Path], step: int = 0) -> None:
        """Pictures (W&B only; the CSV logger leaves them in the run folder)."""
        if self.logger is None or self.kind != "wandb":
            return
        import wandb

        images = {f"figures/{k}": wandb.Image(str(p)) for k, p in paths.items()
                  if Path(p).exists()}
        if images:
            self._wandb_log(images, step)

    def close(self) -> None:
        """Finish the run; a W&B run's files are complete when this returns."""
        if self.logger is not None and self.kind == "wandb":
            import wandb

            self.logger.experiment.finish()
            if wandb.run is None:  # finish() leaves W&B's service writing the run file
                wandb.teardown()


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "/"))
        else:
            out[key] = v
    return out


def make_tracker(kind: str, out_dir: Path, name: str, config: dict[str, Any], *,
                 group: str | None = None, tags: Iterable[str] = (),
                 job_type: str | None = None) -> Tracker:
    """A tracker writing under ``out_dir`` (``csv``: ``out_dir/logs``; ``wandb``: a run in
    ``out_dir/wandb``, offline unless configured). ``group``, ``tags`` and ``job_type`` are
    W&B's (the CSV logger has none)."""
    if kind not in LOGGERS:
        raise ValueError(f"unknown logger {kind!r}; choose one of {LOGGERS}")
    if kind == "none":
        return Tracker()
    if kind == "csv":
        from torchrl.record.loggers import CSVLogger

        tracker = Tracker(CSVLogger(exp_name=name, log_dir=str(out_dir / "logs")), "csv", out_dir)
    else:
        from torchrl.record.loggers import WandbLogger

        configured = os.environ.get("WANDB_MODE") or os.environ.get("WANDB_API_KEY")
        os.environ.setdefault("WANDB_SILENT", "true")
        logger = WandbLogger(exp_name=name, offline=not configured, save_dir=str(out_dir),
                             project=os.environ.get("WANDB_PROJECT", "autospec"),
                             log_env_packages=False, group=group, tags=list(tags),
                             job_type=job_type)
        tracker = Tracker(logger, "wandb", out_dir)
    tracker.hparams(config)
    return tracker


def run_tracker(kind: str, out_dir: Path, scenario: "Scenario", variant: str, seed: int, *,
                group: str | None = None) -> Tracker:
    """The tracker of one run of ``scenario``: named ``<scenario>-<variant>-seed<N>``, tagged
    with the scenario, the variant and ``seed<N>``, of W&B job type ``variant``, in ``group``
    (a sweep's: its folder name)."""
    config = {"scenario": scenario.name, "seed": seed, "variant": variant,
              "search": scenario.search.to_dict(), "train": scenario.train.to_dict()}
    return make_tracker(kind, out_dir, f"{scenario.name}-{variant}-seed{seed}", config,
                        group=group, tags=(scenario.name, variant, f"seed{seed}"),
                        job_type=variant)
