"""Argument checks: what phongkit accepts, one check per kind of argument, for the CLI and
the Python API. (Not the physics checks of a comparison, "validation" in metrics.json.)

Each check returns the value normalised (numpy integers become ``int``) or raises
:class:`~phongkit.errors.InvalidValueError` / :class:`~phongkit.errors.InvalidTypeError`
(both :class:`~phongkit.errors.PhongkitError`) with a one-line message that names the
problem and the fix. ``name`` arguments let the CLI name its options (``--spp``) and the
Python API its keywords (``spp``). Nothing here imports Mitsuba at module level.
"""

from __future__ import annotations

import math
import numbers
import os
import shlex
from collections.abc import Mapping, Sequence

from .errors import InvalidTypeError, InvalidValueError

__all__ = [
    "MAX_SAMPLES_PER_RENDER",
    "MAX_SEED",
    "MAX_SPP",
    "available_memory",
    "check_cache",
    "check_comparison",
    "check_light",
    "check_noise",
    "check_render_budget",
    "check_seed",
    "check_spp",
    "command_line",
    "render_memory",
]

#: Mitsuba's samplers count samples per pixel in 32-bit unsigned integers.
MAX_SPP = 2**32 - 1
#: The JIT variants index the samples of one render (pixels x spp) in 32 bits; past that
#: Mitsuba splits the render into passes, which its AD variants then fail to run.
MAX_SAMPLES_PER_RENDER = 2**32 - 1
#: Seeds are Mitsuba's 32-bit unsigned integers, but phongkit derives the seeds of its
#: independent passes from the one given (offsets of about 2^21) and records them as
#: 32-bit EXR attributes: 2^30 - 1 leaves room for both.
MAX_SEED = 2**30 - 1
#: A render holds each film channel (float32) about four times at its peak: Mitsuba's
#: image block, the developed tensor, its numpy copy and the AOVs split from it (measured
#: on llvm_ad_rgb: ~300 bytes per pixel for `local`'s 20 channels, ~50 for `global`'s 5).
BYTES_PER_CHANNEL = 4 * 4
#: Channels every film has besides the image and the AOVs: alpha and the filter weight.
FILM_EXTRA_CHANNELS = 2
#: CLI option names for :func:`check_comparison`'s messages.
CLI_NAMES = {"spp": "--spp", "global_spp": "--global-spp", "noise": "--noise"}


def _integer(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidTypeError(f"{name} must be an integer, got {value!r} "
                               f"({type(value).__name__}); give a whole number")
    return int(value)


def check_spp(spp: object, name: str = "spp") -> int:
    """Samples per pixel: an integer from 1 to 2^32 - 1 (numpy integers are fine)."""
    value = _integer(spp, name)
    if value <= 0:
        raise InvalidValueError(f"{name} must be a positive integer, got {value}")
    if value > MAX_SPP:
        raise InvalidValueError(f"{name} {value} is more than Mitsuba's samplers can count "
                                f"(at most {MAX_SPP}); give a smaller {name}")
    return value


def check_seed(seed: object, name: str = "seed") -> int:
    """A sampler seed: an integer from 0 to :data:`MAX_SEED`."""
    value = _integer(seed, name)
    if not 0 <= value <= MAX_SEED:
        raise InvalidValueError(f"{name} must be from 0 to {MAX_SEED} (2^30 - 1), got {value}; "
                                "phongkit derives the seeds of its independent passes from "
                                "it, so give a smaller one")
    return value


def check_noise(noise: object, name: str = "noise") -> float:
    """A target relative standard error in (0, 1)."""
    if (isinstance(noise, bool) or not isinstance(noise, numbers.Real)
            or not math.isfinite(float(noise)) or not 0 < float(noise) < 1):
        raise InvalidValueError(f"{name} must be a relative standard error in (0, 1), got "
                                f"{noise!r}; e.g. {name} 0.02 for 2 %")
    return float(noise)


def check_comparison(*, spp: object = None, global_spp: object = None, noise: object = None,
                     names: Mapping[str, str] | None = None) -> None:
    """The sample settings of a comparison: spp, and global_spp or noise (not both).

    ``None`` means "the default" for each; ``names`` maps the keywords to how the caller
    spells them (:data:`CLI_NAMES` for the command line).
    """
    names = {key: key for key in ("spp", "global_spp", "noise")} | dict(names or {})
    if spp is not None:
        check_spp(spp, names["spp"])
    if global_spp is not None:
        check_spp(global_spp, names["global_spp"])
    if global_spp is not None and noise is not None:
        raise InvalidValueError(f"give either {names['global_spp']} or {names['noise']}, "
                                "not both")
    if noise is not None:
        check_noise(noise, names["noise"])


def check_light(light: object, n_emitters: int) -> int | None:
    """``None`` (every light) or the index of one of the scene's ``n_emitters``."""
    if light is None:
        return None
    value = _integer(light, "light")
    if not 0 <= value < n_emitters:
        have = (f"it has {n_emitters} emitter{'s' if n_emitters != 1 else ''} (indices 0 to "
                f"{n_emitters - 1})" if n_emitters else "it has no emitters")
        raise InvalidValueError(f"light {value} is not an emitter of the scene: {have}; give "
                                "one of those indices, or light=None for all of them")
    return value


def check_cache(cache: object) -> object:
    """``None`` or a :class:`~phongkit.cache.ReferenceCache`."""
    from .cache import ReferenceCache

    if cache is None or isinstance(cache, ReferenceCache):
        return cache
    hint = (f"pass cache=ReferenceCache({str(cache)!r})"
            if isinstance(cache, (str, os.PathLike)) else "pass a ReferenceCache or None")
    raise InvalidTypeError(f"cache must be a phongkit.cache.ReferenceCache or None, got the "
                           f"{type(cache).__name__} {cache!r}; {hint}")


# ------------------------------------------------------------------ render budget


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux MemAvailable), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def render_memory(resolution: tuple[int, int], channels: int) -> int:
    """Estimated peak bytes of one render of ``channels`` image + AOV channels."""
    width, height = resolution
    return width * height * (channels + FILM_EXTRA_CHANNELS) * BYTES_PER_CHANNEL


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 / 10 else f"{n / 2**20:.0f} MiB"


def check_render_budget(resolution: tuple[int, int], spp: int, channels: int,
                        what: str = "the render") -> None:
    """Refuse, before anything is allocated, a render that cannot run here: more samples
    than Mitsuba indexes in one render, or more memory than is available."""
    width, height = resolution
    samples = width * height * int(spp)
    needed = render_memory(resolution, channels)
    available = available_memory()
    too_much_memory = available is not None and needed > available
    too_many_samples = samples > MAX_SAMPLES_PER_RENDER
    if not (too_much_memory or too_many_samples):
        return
    memory = f"about {_gib(needed)} of memory"
    if too_much_memory:
        memory += f" ({_gib(available)} are available)"
    problems = [f"it needs {memory}"]
    if too_many_samples:
        most = MAX_SAMPLES_PER_RENDER // (width * height)
        problems.append(f"{samples} samples, more than the 2^32 Mitsuba handles in one render "
                        f"(at most {most} spp at this resolution)")
    raise InvalidValueError(f"{what} at {width}x{height} and {spp} spp is too big: "
                            f"{' and '.join(problems)}; lower the resolution (--res) or the "
                            "samples (--spp)")


# ------------------------------------------------------------------ the command line


def command_line(command: str, positional: Sequence[object],
                 options: Mapping[str, object]) -> str:
    """THE builder of the ``phongkit`` command lines that the pages show (the command
    that regenerates a report, runs or resumes a sweep), quoted for a POSIX shell.

    ``options`` maps option names as the CLI spells them without the dashes
    (``global_spp`` for ``--global-spp``, ``o`` for ``-o``) to values: ``None`` and
    ``False`` are left out, ``True`` is a bare flag, a list repeats the option per item.
    """
    args = ["phongkit", command, *(str(p) for p in positional)]
    for name, value in options.items():
        if value is None or value is False:
            continue
        flag = f"-{name}" if len(name) == 1 else "--" + name.replace("_", "-")
        values = value if isinstance(value, (list, tuple)) else [value]
        for item in values:
            args += [flag] if item is True else [flag, str(item)]
    return shlex.join(args)
