"""``phongkit`` and ``python -m phongkit``: the command line, interruptible from the start.

Until :mod:`phongkit.cli` (click and its commands) has loaded and installed its own
handlers, Ctrl-C and SIGTERM end the start-up with the same one line and exit code as
later (130, 143) instead of a traceback: nothing has been written yet.

The process ends with ``os._exit`` once the command is done and its output flushed:
after an interruption Mitsuba's worker threads may still be winding a cancelled render
down and the interpreter's shutdown crashes (measured: SIGSEGV, "PyThreadState_Get: the
GIL is released"), and a signal during the shutdown, when Python has put the default
handlers back, would replace the exit code by its own. Every file is complete by then
(written, flushed and renamed into place).
"""

from __future__ import annotations

import os
import signal
import sys

_CODES = {signal.SIGINT: (130, "interrupted"), signal.SIGTERM: (143, "terminated")}


def _stop_start_up(signum: int, frame: object) -> None:
    code, what = _CODES[signum]
    sys.stderr.write(f"phongkit: error: {what}; nothing half-written was left behind\n")
    raise SystemExit(code)


def main() -> None:
    for signum in _CODES:
        signal.signal(signum, _stop_start_up)
    try:
        from .cli import main as cli_main

        cli_main()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


if __name__ == "__main__":
    main()
