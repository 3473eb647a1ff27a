"""The progress facility the CLI hands down: ``progress(stage, done, total)``.

Nothing below the CLI prints to the terminal; long work (compare, report, sweep) calls the
``progress`` it was given as it advances, and :func:`silent` when none was.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Progress", "silent"]

#: progress(stage, done, total): called as work advances; the CLI draws it.
Progress = Callable[[str, int, int], None]


def silent(stage: str, done: int, total: int) -> None:
    """The progress of work nobody watches: nothing."""
