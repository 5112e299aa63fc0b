"""Benchmarks: speed scripts and paper-figure reproductions (each has ``main(argv)``)."""

import subprocess
from pathlib import Path


def current_commit() -> str:
    """The short hash of the checkout's HEAD, for a results file's metadata ("unknown" outside
    a git checkout)."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent,
                              check=True).stdout.strip() or "unknown"
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
