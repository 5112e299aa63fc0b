"""What a run and a sweep print while they work: a search bar, a sweep bar and TorchRL's
console level.

On a terminal the bars are tqdm bars (the search's above the trainer's per-edge bar, whose
label :func:`edge_label` gives); elsewhere (a log file, CI) each update is one plain line.
Messages go through :meth:`SearchProgress.write` / :meth:`SweepProgress.write`, which print
above a bar without breaking it.
"""

from __future__ import annotations

import logging
import os
import sys
from contextvars import ContextVar
from typing import Any, Callable, Iterable, Mapping

__all__ = ["SearchProgress", "SweepProgress", "edge_label", "set_console_level"]

_EDGE: ContextVar[str] = ContextVar("autospec_edge_in_training", default="edge")


def edge_label() -> str:
    """The label of the edge being learned now (``edge S->T``), for the trainer's bar."""
    return _EDGE.get()


def set_console_level(verbose: bool) -> None:
    """TorchRL's console: warnings only, or (``verbose``) its INFO lines too.

    TorchRL sets its logger's level from ``RL_LOGGING_LEVEL`` when it is imported (resetting
    whatever was set before), so the variable decides for an import still to come, in this
    process and in the workers it starts; a TorchRL imported already is set directly. A
    ``RL_LOGGING_LEVEL`` of the user's own is kept unless ``verbose``.
    """
    if verbose or "RL_LOGGING_LEVEL" not in os.environ:
        os.environ["RL_LOGGING_LEVEL"] = "INFO" if verbose else "WARNING"
    if "torchrl" in sys.modules:
        level = os.environ["RL_LOGGING_LEVEL"]
        logger = logging.getLogger("torchrl")
        logger.setLevel(level)
        for handler in logger.handlers:
            handler.setLevel(level)


def _is_tty(stream: Any) -> bool:
    return bool(getattr(stream, "isatty", lambda: False)())


class SearchProgress:
    """Edges learned, refinements accepted and the best path probability so far.

    :param finals: the graph's final vertices (a path counts once it reaches one).
    :param source: the graph's source vertex.
    :param tty: draw a bar (default: whether stderr is a terminal); otherwise log lines.
    :param log: where plain lines and messages go.
    """

    def __init__(self, finals: Iterable[str], source: str, *, tty: bool | None = None,
                 log: Callable[[str], None] = print) -> None:
        self.finals = set(finals)
        self.edges = 0
        self.refinements = 0
        """refinements accepted"""
        self.rounds = 0
        """edges handed to the refinement operators"""
        self.best: dict[str, tuple[float, tuple[str, ...]]] = {source: (1.0, (source,))}
        self._log = log
        self._bar = None
        if _is_tty(sys.stderr) if tty is None else tty:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=None, bar_format="{desc} [{elapsed}]", position=0)
        self._edge = ""
        self._show()

    def write(self, message: str) -> None:
        """Print ``message`` (above the bar on a terminal)."""
        if self._bar is not None:
            self._bar.write(message)
        else:
            self._log(message)

    def best_path(self) -> tuple[float, tuple[str, ...]] | None:
        """The most probable path into a final vertex found so far (None before any)."""
        found = [b for v, b in self.best.items() if v in self.finals]
        return max(found) if found else None

    def status(self) -> str:
        best = self.best_path()
        path = "no path yet" if best is None else \
            f"best path p={best[0]:.3f} ({'->'.join(best[1])})"
        return (f"{self.edges} edge{'s' * (self.edges != 1)} learned, {self.rounds} "
                f"refinement round{'s' * (self.rounds != 1)} ({self.refinements} accepted), "
                f"{path}")

    def edge_started(self, source: str, target: str) -> None:
        self._edge = f"edge {source}->{target}"
        _EDGE.set(self._edge)
        self._show()

    def edge_done(self, source: str, target: str, p: float) -> None:
        self.edges += 1
        if source in self.best:
            q, path = self.best[source]
            if q * p > self.best.get(target, (-1.0,))[0] and target not in path:
                self.best[target] = (q * p, path + (target,))
        self._update()

    def refined(self, attempts: Iterable[Mapping[str, Any]]) -> None:
        """One refinement round's attempts (``RefinementAttempt.to_dict()`` rows)."""
        attempts = list(attempts)
        if not attempts:                            # the refinement budget was spent
            return
        self.rounds += 1
        self.refinements += sum(bool(a["accepted"]) for a in attempts)
        self._update()

    def _show(self) -> None:
        if self._bar is not None:
            self._bar.set_description_str(f"search{f' ({self._edge})' if self._edge else ''}: "
                                          f"{self.status()}")

    def _update(self) -> None:
        if self._bar is not None:
            self._show()
        else:
            self._log(f"search: {self.status()}")

    def close(self) -> None:
        _EDGE.set("edge")
        if self._bar is not None:
            self._bar.close()


class SweepProgress:
    """Trials done, running and failed.

    :param total: trials to run in this session.
    :param tty: draw a bar (default: whether stderr is a terminal); otherwise log lines.
    :param log: where plain lines and messages go.
    """

    def __init__(self, total: int, *, tty: bool | None = None,
                 log: Callable[[str], None] = print) -> None:
        self.total, self.done, self.failed, self.running = total, 0, 0, 0
        self._log = log
        self._bar = None
        if _is_tty(sys.stderr) if tty is None else tty:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc="sweep", unit="trial",
                             bar_format="{desc} {bar} [{elapsed}]")
            self._bar.set_description_str(f"sweep: {self.status()}")

    def write(self, message: str) -> None:
        """Print ``message`` (above the bar on a terminal)."""
        if self._bar is not None:
            self._bar.write(message)
        else:
            self._log(message)

    def status(self) -> str:
        return (f"{self.done}/{self.total} done, {self.running} running, "
                f"{self.failed} failed")

    def update(self, *, running: int, trial: str | None = None, done: bool = False,
               failed: bool = False) -> None:
        """``running`` trials are in flight now; ``trial`` just finished (``done``) or gave
        up (``failed``), or just started (neither)."""
        self.running = running
        self.done += done
        self.failed += failed
        if self._bar is not None:
            self._bar.update(done + failed)
            self._bar.set_description_str(f"sweep{f' ({trial})' if trial else ''}: "
                                          f"{self.status()}")
        elif done or failed:
            self._log(f"sweep: {self.status()}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
