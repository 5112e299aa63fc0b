"""Experiment tracking through TorchRL's loggers, offline (no network)."""

from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from autospec.tracking import make_tracker


def _picture(path: Path) -> Path:
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    fig.savefig(path)
    plt.close(fig)
    return path


def test_csv_tracker_writes_scalars(tmp_path):
    t = make_tracker("csv", tmp_path, "run", {"search": {"threshold": 0.9}})
    t.scalar("edge/success_probability", 0.5, 100)
    t.event("refine/attempt", {"operator": "or"}, 100)
    t.close()
    files = list((tmp_path / "logs").rglob("*.csv"))
    assert any("success_probability" in f.name for f in files)
    assert "0.5" in next(f for f in files if "success_probability" in f.name).read_text()


def test_wandb_tracker_runs_offline(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    t = make_tracker("wandb", tmp_path, "run", {"seed": 0})
    t.scalar("final/success_probability", 1.0, 10)
    t.event("refine/attempt", {"operator": "seq"}, 10)
    t.images({"layout": _picture(tmp_path / "p.png")})
    t.close()
    runs = list(tmp_path.rglob("offline-run-*"))
    assert runs, "no offline W&B run was written"


def test_unknown_logger_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown logger"):
        make_tracker("tensorboard", tmp_path, "x", {})
