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


def commit_note(note: str, extra: str = "") -> str:
    """``note``, then ``extra`` (a sentence the caller adds), then the commit measured at."""
    return note + (f" {extra}" if extra else "") + f" Commit {current_commit()}."


def save_results(stem: str | Path, markdown: str, csv_text: str) -> None:
    """Write ``STEM.md`` and ``STEM.csv`` (creating their folder) and print the Markdown."""
    Path(f"{stem}.md").parent.mkdir(parents=True, exist_ok=True)
    Path(f"{stem}.md").write_text(markdown)
    Path(f"{stem}.csv").write_text(csv_text)
    print(markdown, end="")
