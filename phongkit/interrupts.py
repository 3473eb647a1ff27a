"""Ctrl-C and SIGTERM for the command line: raised where Python can unwind, never inside
Mitsuba.

The CLI turns both signals into exceptions (``KeyboardInterrupt``, :class:`Terminated`)
so that every clean-up runs: temporary files and staging folders are removed and the
process ends with one line. But an exception raised while C++ code is calling Python --
a Python plugin constructed or traced by Mitsuba, an extension module initialising, a
log callback -- unwinds through C++ and ends in ``std::terminate``, a segfault or an
unrelated error (all measured with Mitsuba 3.9). So the handler looks at where Python
was interrupted: inside such a call it notes the signal and looks again every 20 ms
(SIGALRM), raising once Python is back in phongkit's or click's own code. A block that
must not be cut in two (a probe folder made, then removed) holds the signals the same way
(:func:`deferred`).

Standard library only.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["Terminated", "deferred", "install", "interrupt_in", "restore", "stop_listening"]

#: Frames of code that C++ calls into: no exception may be raised there.
_UNSAFE_PARTS = tuple(f"{os.sep}{name}{os.sep}" for name in ("mitsuba", "drjit", "plugins"))
_UNSAFE_FILES = ("backend.py",)  # its log appender runs inside Mitsuba's Log()
_RETRY_S = 0.02
_pending: list[int] = []
_deferring = 0  # blocks inside deferred()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every clean-up runs; the CLI exits with 143
    instead of 130."""


def _inside_cpp_callback(frame: FrameType | None) -> bool:
    while frame is not None:
        name = frame.f_code.co_filename
        if (name.startswith("<frozen importlib") or any(p in name for p in _UNSAFE_PARTS)
                or os.path.basename(name) in _UNSAFE_FILES):
            return True
        frame = frame.f_back
    return False


def _on_signal(signum: int, frame: FrameType | None) -> None:
    if signum != signal.SIGALRM and not _pending:
        _pending.append(signum)
    if not _pending:
        return
    if _deferring or _inside_cpp_callback(frame):
        signal.setitimer(signal.ITIMER_REAL, _RETRY_S)  # look again soon
        return
    first = _pending.pop()
    signal.setitimer(signal.ITIMER_REAL, 0)
    raise Terminated() if first == signal.SIGTERM else KeyboardInterrupt()


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Ctrl-C and SIGTERM wait until the block is done (then raise within 20 ms): for a
    step whose undoing must not be cut off, such as a probe folder made and removed."""
    global _deferring
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1


def install() -> dict:
    """Install the handlers (main thread only); returns the ones they replace."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    _pending.clear()
    return {signum: signal.signal(signum, _on_signal)
            for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGALRM)}


def restore(previous: dict) -> None:
    """Put back what :func:`install` replaced."""
    if previous:
        signal.setitimer(signal.ITIMER_REAL, 0)
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def stop_listening() -> None:
    """While the process ends after an interruption: further signals change nothing
    (a second Ctrl-C, or the one Mitsuba swallowed and phongkit raised itself)."""
    _pending.clear()
    if threading.current_thread() is threading.main_thread():
        signal.setitimer(signal.ITIMER_REAL, 0)
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGALRM):
            signal.signal(signum, signal.SIG_IGN)


def interrupt_in(error: BaseException | None) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM behind ``error``, if any: extension modules turn an
    interrupt during their import into an ImportError whose cause it is."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None
