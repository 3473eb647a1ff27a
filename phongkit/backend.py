"""Choosing the Mitsuba variant, checking Dr.Jit's LLVM, registering the plugins.

Everything that renders goes through :func:`init` first (``load_scene`` and
``render`` call it implicitly), so a missing libLLVM is reported as one line
before Dr.Jit compiles a kernel and aborts the process.
"""

from __future__ import annotations

import os
import re
import signal
import threading
import warnings
from collections.abc import Callable

import drjit as dr
import mitsuba as mi

from .errors import PhongkitError

#: Preferred variants, best first; ``scalar_rgb`` is only used when asked for.
AUTO_VARIANTS = ("cuda_ad_rgb", "llvm_ad_rgb")

#: Dr.Jit 1.5's LLVM backend aborts with "Cannot select ... fminimum" on
#: LLVM 14, 15 and 16 (measured); 19 works. 17 and 18 were not available to test.
MIN_LLVM_MAJOR = 17

LLVM_FIX = "install libLLVM 19 with: apt-get update && apt-get install -y libllvm19"

_registered_for: str | None = None


def llvm_version() -> tuple[int, int, int] | None:
    """The libLLVM version Dr.Jit loaded, or None if it found none."""
    version = tuple(dr.detail.llvm_version())
    return None if version[0] < 0 else version


def check_llvm() -> None:
    """Raise a one-line :class:`PhongkitError` if Dr.Jit's LLVM backend would crash."""
    version = llvm_version()
    override = os.environ.get("DRJIT_LIBLLVM_PATH")
    where = f" (DRJIT_LIBLLVM_PATH={override})" if override else ""
    if version is None:
        if override:
            raise PhongkitError(f"Dr.Jit could not use the libLLVM at DRJIT_LIBLLVM_PATH="
                                f"{override}; unset it or {LLVM_FIX}")
        raise PhongkitError(f"Dr.Jit found no libLLVM; {LLVM_FIX}")
    if version[0] < MIN_LLVM_MAJOR:
        found = ".".join(map(str, version))
        raise PhongkitError(
            f"Dr.Jit loaded libLLVM {found}{where}, which crashes its LLVM backend "
            f"(needs >= {MIN_LLVM_MAJOR}); {LLVM_FIX}")


def _cuda_works() -> bool:
    try:
        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # noqa: BLE001 - no driver, no device: simply not available
        return False


def pick_variant() -> str:
    """``cuda_ad_rgb`` when a CUDA device works, else ``llvm_ad_rgb``."""
    available = mi.variants()
    if "cuda_ad_rgb" in available and _cuda_works():
        return "cuda_ad_rgb"
    if "llvm_ad_rgb" in available:
        return "llvm_ad_rgb"
    raise PhongkitError("this Mitsuba build has neither cuda_ad_rgb nor llvm_ad_rgb; "
                        "reinstall it with: pip install 'mitsuba>=3.9,<3.10'")


def init(variant: str | None = None) -> str:
    """Select a Mitsuba variant and register phongkit's plugins for it.

    ``variant=None`` keeps a variant that is already set (if it is an RGB
    variant phongkit supports) or picks the best one with :func:`pick_variant`.
    Call it again after any ``mi.set_variant``: Mitsuba registers plugins per
    variant. Returns the active variant.
    """
    global _registered_for
    current = mi.variant()
    if variant is None:
        variant = current if current in (*AUTO_VARIANTS, "scalar_rgb") else pick_variant()
    if variant not in mi.variants():
        raise PhongkitError(f"unknown Mitsuba variant {variant!r}; use one of "
                            f"{', '.join(v for v in mi.variants() if v.endswith('_rgb'))}")
    if not variant.endswith("_rgb"):
        raise PhongkitError(f"variant {variant!r} is not supported: phongkit works in RGB; "
                            "use llvm_ad_rgb or cuda_ad_rgb")
    if variant.startswith("llvm"):
        check_llvm()
    if variant.startswith("cuda") and not _cuda_works():
        raise PhongkitError(f"variant {variant} needs a working NVIDIA GPU and CUDA driver, "
                            "and Dr.Jit found none; use --variant llvm_ad_rgb (the default "
                            "without a GPU)")
    if variant.startswith("scalar"):
        warnings.warn("scalar_rgb runs phongkit's Python plugins about 100x slower than "
                      "llvm_ad_rgb; use it only for tiny renders", stacklevel=2)
    if current != variant:
        mi.set_variant(variant)
    watch_for_cancelled_renders()
    if _registered_for != variant:
        from .plugins import register_all

        register_all()
        _registered_for = variant
    return variant


def ensure_ready() -> str:
    """Make sure a variant is set and the plugins are registered for it."""
    if _registered_for is None or _registered_for != mi.variant():
        return init()
    return _registered_for


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
#: What Mitsuba logs when Ctrl-C cancels a render: it then returns the partial image as
#: if it were finished and, with nested renders, swallows the signal (measured: `render
#: -t global` wrote a half-rendered EXR and exited 0).
_CANCELLED = "Received interrupt signal"
_cancelled = False


class _LogAppender(mi.Appender):
    """Notes Mitsuba's cancellations; sends its log lines, without colour codes, to a
    function (the CLI's stderr) when given one."""

    def __init__(self, write: Callable[[str], None] | None) -> None:
        super().__init__()
        self._write = write

    def append(self, level: mi.LogLevel, text: str) -> None:
        global _cancelled
        if _CANCELLED in text:
            _cancelled = True  # raising here would unwind through Mitsuba's C++ (abort)
            return  # whoever checks says so, in one line
        if self._write is not None:
            self._write(_ANSI.sub("", text).rstrip())

    def log_progress(self, *args: object) -> None:  # Mitsuba's progress bars: not wanted
        pass


def watch_for_cancelled_renders() -> None:
    """Listen for Mitsuba's Ctrl-C cancellations (see :func:`after_render`),
    keeping its own log output as it is."""
    logger = mi.logger()
    if not any(isinstance(logger.appender(i), _LogAppender)
               for i in range(logger.appender_count())):
        logger.add_appender(_LogAppender(None))


def after_render() -> None:
    """Call after every ``mi.render``; it undoes two things Mitsuba 3.9 does on Ctrl-C.

    1. A render with a Python integrator (local_phong, light_paths) leaves Mitsuba's own
       SIGINT handler installed, and a later Ctrl-C then crashes the process (measured:
       "free(): invalid pointer", SIGSEGV): Python's handler is put back.
    2. Ctrl-C during a render cancels it and Mitsuba returns the partial image as if it
       were finished: raise KeyboardInterrupt instead, so that it is never used.
    """
    global _cancelled
    if threading.current_thread() is threading.main_thread():
        handler = signal.getsignal(signal.SIGINT)
        if handler is not None:  # None: a handler Python did not install; leave it
            signal.signal(signal.SIGINT, handler)
    if _cancelled:
        _cancelled = False
        raise KeyboardInterrupt


def send_log_to(write: Callable[[str], None] | None) -> None:
    """Send Mitsuba's log (warnings and errors; it prints them on stdout otherwise) to
    ``write(line)``, or nowhere with ``None``: stdout stays free for results.
    Cancellations are still noticed."""
    logger = mi.logger()
    logger.clear_appenders()
    logger.add_appender(_LogAppender(write))
