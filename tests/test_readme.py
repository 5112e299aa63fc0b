"""The README's Python blocks run as written (the training one with a smaller frame budget)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).parent.parent / "README.md"


def python_blocks(section: str) -> list[str]:
    """The ```python blocks of the README section titled ``section``."""
    text = README.read_text()
    start = text.index(f"\n## {section}\n")
    end = text.find("\n## ", start + 1)
    return re.findall(r"```python\n(.*?)```", text[start:end if end > 0 else None], re.S)


def run(code: str, tmp_path: Path) -> str:
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_the_hand_built_task_and_the_edge_env_blocks_run(tmp_path):
    blocks = python_blocks("Quickstart: Python")
    hand_built = next(b for b in blocks if "compile_graph" in b)
    envs = next(b for b in blocks if "gymnasium.make" in b)
    out = run(hand_built + "\n" + envs + "\nprint(rollout.batch_size, edge.observation_space)",
              tmp_path)
    assert "start" in out and "MID" in out and "torch.Size([64, 15])" in out


@pytest.mark.slow
def test_the_own_torchrl_loop_block_trains_and_feeds_the_operators(tmp_path):
    (block,) = python_blocks("Train an edge with your own TorchRL loop")
    assert "total_frames=20_480" in block
    out = run(block.replace("total_frames=20_480", "total_frames=4_096"), tmp_path)
    rates = [float(x) for x in re.findall(r"^success: ([0-9.]+)$", out, re.M)]
    assert rates, out
    operators = re.findall(r"^(reach|avoid|seq|add|past|or) (?:declined|proposes)", out, re.M)
    assert operators, out


def test_the_search_quickstart_runs_on_a_tiny_scenario(tmp_path):
    (block,) = [b for b in python_blocks("Quickstart: Python") if "run_scenario(" in b]
    tiny = Path(__file__).parent / "data" / "tiny.toml"
    assert 'load_scenario("or_refine")' in block
    out = run(block.replace('load_scenario("or_refine")', f"load_scenario({str(tiny)!r})"),
              tmp_path)
    assert re.search(r"^[01]\.[0-9]+ (None|\()", out, re.M), out   # success, then the path
