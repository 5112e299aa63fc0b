"""Experiment tracking through TorchRL's loggers (CSV by default, Weights & Biases, or none).

W&B runs offline unless the user configured otherwise (``WANDB_MODE`` / ``wandb login``):
nothing here needs a network. Keys are namespaced: ``edge/…``, ``search/…``, ``refine/…``,
``final/…``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["Tracker", "make_tracker", "LOGGERS"]

LOGGERS = ("csv", "wandb", "none")


class Tracker:
    """A thin facade over a TorchRL logger (or nothing)."""

    def __init__(self, logger: Any = None, kind: str = "none", out_dir: Path | None = None) -> None:
        self.logger = logger
        self.kind = kind
        self.out_dir = out_dir

    def scalar(self, name: str, value: float, step: int) -> None:
        if self.logger is not None:
            self.logger.log_scalar(name, float(value), step=int(step))

    def hparams(self, config: dict[str, Any]) -> None:
        if self.logger is None:
            return
        flat = {k: (json.dumps(v) if isinstance(v, (dict, list)) else v)
                for k, v in _flatten(config).items()}
        self.logger.log_hparams(flat)

    def event(self, name: str, payload: dict[str, Any], step: int) -> None:
        """A structured event (e.g. a refinement): a line of ``events.jsonl`` beside the CSV
        files, a text entry for W&B."""
        if self.logger is None:
            return
        text = json.dumps(payload, default=str)
        if self.kind == "wandb":
            self.logger.experiment.log({name: text}, step=int(step))
        elif self.out_dir is not None:
            path = self.out_dir / "logs" / "events.jsonl"
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("a") as f:
                f.write(json.dumps({"name": name, "step": int(step), "payload": payload},
                                   default=str) + "\n")

    def images(self, paths: dict[str, Path]) -> None:
        if self.logger is None or self.kind != "wandb":
            return
        import wandb

        self.logger.experiment.log({k: wandb.Image(str(p)) for k, p in paths.items()
                                    if Path(p).exists()})

    def close(self) -> None:
        if self.logger is not None and hasattr(self.logger, "experiment") and self.kind == "wandb":
            self.logger.experiment.finish()


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "/"))
        else:
            out[key] = v
    return out


def make_tracker(kind: str, out_dir: Path, name: str, config: dict[str, Any]) -> Tracker:
    """A tracker writing under ``out_dir`` (``csv``: ``out_dir/logs``; ``wandb``: offline run)."""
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
                             log_env_packages=False)
        tracker = Tracker(logger, "wandb", out_dir)
    tracker.hparams(config)
    return tracker
