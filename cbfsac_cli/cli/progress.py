"""The rich progress display shared by the commands that run episodes."""

from __future__ import annotations

from collections import defaultdict

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class EpisodeProgress:
    """A bar per row (or one overall) with the live success rate of the episodes finished so far."""

    def __init__(self, console: Console, rows: dict[str, int], done_before: dict[str, tuple[int, int]] | None = None):
        self.progress = Progress(
            TextColumn("{task.description:<22}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[note]}"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
            console=console, transient=False,
        )
        self.counts: dict[str, list[int]] = defaultdict(lambda: [0, 0])  # row -> [successes, finished]
        self.tasks = {}
        for label, total in rows.items():
            s, n = (done_before or {}).get(label, (0, 0))
            self.counts[label] = [s, n]
            self.tasks[label] = self.progress.add_task(label, total=total, completed=n, note=self._rate(s, n))

    @staticmethod
    def _rate(successes: int, finished: int) -> str:
        return "success " + (f"{successes / finished:.2f} ({finished})" if finished else "-")

    def add_counter(self, label: str, total: int, note: str = "") -> None:
        """A bar that counts something else than episodes (SAC updates), its note free text."""
        self.tasks[label] = self.progress.add_task(label, total=total, note=note)

    def set_counter(self, label: str, completed: int, note: str) -> None:
        """Thread-safe (rich's Progress locks): the asynchronous learner's reports arrive on a thread."""
        self.progress.update(self.tasks[label], completed=completed, note=note)

    def __enter__(self) -> EpisodeProgress:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def advance(self, label: str, success: bool) -> None:
        count = self.counts[label]
        count[0] += int(success)
        count[1] += 1
        self.progress.update(self.tasks[label], advance=1, note=self._rate(*count))
