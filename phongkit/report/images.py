"""Pictures for the report: linear radiance -> sRGB PNG, false-colour maps, colour bars, plots.

Numpy and matplotlib only: everything here works on finished images.

* Radiance images share ONE exposure per scene (:func:`exposure_for`): the scale that maps
  the global render's 99th-percentile luminance to :data:`EXPOSURE_TARGET`; then the sRGB
  transfer function (IEC 61966-2-1, :func:`phongkit.colorimetry.srgb_encode`) on
  values clipped to [0, 1].
* Signed terms are shown as luminance in a diverging map centred on zero with symmetric
  limits ``+-P99(|Y|)`` (:func:`signed_limit`); magnitudes in ``magma`` from 0.
* Small images are enlarged by an integer factor with nearest-neighbour so that the page
  stays crisp in browsers that smooth enlarged images; the page also asks for
  ``image-rendering: pixelated``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..colorimetry import srgb_encode
from ..files import atomic_write
from ..metrics import LUMINANCE_WEIGHTS

#: The global render's 97th-percentile luminance is shown at this display value (before sRGB).
#: (The 99th lands on the Cornell box's ceiling hot spot and leaves the room dim.)
EXPOSURE_TARGET = 0.9
EXPOSURE_PERCENTILE = 97.0
#: Symmetric limits of signed maps: this percentile of |Y| (robust to a few hot pixels).
SIGNED_PERCENTILE = 99.0
DIVERGING_CMAP = "RdBu_r"     # red: positive, blue: negative, white: zero
MAGNITUDE_CMAP = "magma"
#: Images smaller than this (longest side, pixels) are enlarged by an integer factor.
MIN_DISPLAY_SIZE = 256


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of an HxWx3 linear image (signed images stay signed)."""
    return np.asarray(rgb, dtype=np.float64) @ LUMINANCE_WEIGHTS


# ---------------------------------------------------------------------- radiance -> PNG

@dataclass(frozen=True)
class Exposure:
    """The linear scale applied to every radiance image of a scene, and why."""

    scale: float
    stops: float          # log2(scale)
    reference_level: float  # the global render's P99 luminance

    def describe(self) -> str:
        return (f"linear radiance x {self.scale:.4g} ({self.stops:+.2f} stops): the global "
                f"render's {EXPOSURE_PERCENTILE:g}th-percentile luminance "
                f"({self.reference_level:.4g}) is shown at {EXPOSURE_TARGET:g}; then the sRGB "
                "transfer function (IEC 61966-2-1) on values clipped to "
                "[0, 1]")


def exposure_for(global_rgb: np.ndarray) -> Exposure:
    """One exposure per scene, chosen on the global (path-traced) render."""
    level = float(np.percentile(luminance(global_rgb), EXPOSURE_PERCENTILE))
    if not (math.isfinite(level) and level > 0):
        level = float(max(luminance(global_rgb).max(), 0.0)) or 1.0 / EXPOSURE_TARGET
    scale = EXPOSURE_TARGET / level
    return Exposure(scale=scale, stops=math.log2(scale), reference_level=level)


def srgb8(rgb: np.ndarray, exposure: Exposure) -> np.ndarray:
    """Linear HxWx3 radiance -> uint8 sRGB for display."""
    linear = np.clip(np.asarray(rgb, dtype=np.float64) * exposure.scale, 0.0, 1.0)
    encoded = srgb_encode(linear)
    return np.round(np.clip(encoded, 0.0, 1.0) * 255.0).astype(np.uint8)


# ---------------------------------------------------------------------- false colour

@dataclass(frozen=True)
class ColourScale:
    """A colour map with its limits, as the page states it."""

    cmap: str
    vmin: float
    vmax: float
    label: str

    def to_rgba8(self, values: np.ndarray) -> np.ndarray:
        import matplotlib

        span = self.vmax - self.vmin
        t = (np.asarray(values, dtype=np.float64) - self.vmin) / (span if span > 0 else 1.0)
        rgba = matplotlib.colormaps[self.cmap](np.clip(t, 0.0, 1.0))
        return np.round(rgba[..., :3] * 255.0).astype(np.uint8)

    def css_gradient(self, stops: int = 17) -> str:
        """A CSS linear-gradient drawing this colour map left (vmin) to right (vmax)."""
        import matplotlib

        cmap = matplotlib.colormaps[self.cmap]
        parts = []
        for i in range(stops):
            r, g, b, _ = cmap(i / (stops - 1))
            parts.append(f"rgb({round(255 * r)},{round(255 * g)},{round(255 * b)}) "
                         f"{100 * i / (stops - 1):.1f}%")
        return "linear-gradient(to right, " + ", ".join(parts) + ")"

    def ticks(self, n: int = 5) -> list[tuple[float, str]]:
        """(position in %, label) pairs for the colour bar."""
        values = np.linspace(self.vmin, self.vmax, n)
        return [(100.0 * i / (n - 1), format_tick(v)) for i, v in enumerate(values)]

    @property
    def signed(self) -> bool:
        return self.vmin < 0 < self.vmax


def format_tick(value: float) -> str:
    if value == 0 or abs(value) < 1e-12:
        return "0"
    text = f"{value:.3g}"
    return text.replace("-", "\u2212")


def signed_limit(maps: Sequence[np.ndarray], percentile: float = SIGNED_PERCENTILE) -> float:
    """Symmetric limit for signed maps: the percentile of |value| over all of them."""
    pooled = np.concatenate([np.abs(np.asarray(m, dtype=np.float64)).ravel() for m in maps])
    limit = float(np.percentile(pooled, percentile)) if pooled.size else 0.0
    if not (math.isfinite(limit) and limit > 0):
        limit = float(pooled.max()) if pooled.size and pooled.max() > 0 else 1.0
    return limit


def magnitude_limit(values: np.ndarray, percentile: float = SIGNED_PERCENTILE) -> float:
    values = np.asarray(values, dtype=np.float64)
    limit = float(np.percentile(values, percentile)) if values.size else 0.0
    if not (math.isfinite(limit) and limit > 0):
        limit = float(values.max()) if values.size and values.max() > 0 else 1.0
    return limit


# ---------------------------------------------------------------------- PNG files

def display_factor(shape: tuple[int, ...]) -> int:
    """Integer nearest-neighbour enlargement for small images (1 for big ones)."""
    longest = max(int(shape[0]), int(shape[1]))
    return max(1, math.ceil(MIN_DISPLAY_SIZE / max(longest, 1)))


def write_png(path: Path, rgb8: np.ndarray) -> None:
    """Write an HxWx3 uint8 image as PNG, enlarged with nearest-neighbour if small
    (with Pillow, which matplotlib depends on: RGB without the alpha channel that
    matplotlib's imsave adds, in half its time)."""
    from PIL import Image as PillowImage

    factor = display_factor(rgb8.shape)
    if factor > 1:
        rgb8 = np.repeat(np.repeat(rgb8, factor, axis=0), factor, axis=1)
    buffer = io.BytesIO()
    # zlib level 1: a third of the default level's time for ~10 % larger files (measured)
    PillowImage.fromarray(np.ascontiguousarray(rgb8, dtype=np.uint8)).save(
        buffer, format="png", compress_level=1)
    atomic_write(path, buffer.getvalue())


# ---------------------------------------------------------------------- plots (SVG)

_RC = {"svg.fonttype": "none", "svg.hashsalt": "phongkit", "font.size": 10,
       "axes.spines.top": False, "axes.spines.right": False, "font.family": "sans-serif"}


def _svg(fig) -> str:  # noqa: ANN001 - a matplotlib Figure
    """The figure as SVG, laid out by its ``tight_layout`` (which the plots call): no
    ``bbox_inches="tight"``, whose second draw of the figure took half the time."""
    buffer = io.StringIO()
    fig.savefig(buffer, format="svg", metadata={"Date": None})
    return buffer.getvalue()


def _histogram(ax, values: np.ndarray, value_range: tuple[float, float], colour: str,
               *, log: bool = False) -> None:  # noqa: ANN001 - a matplotlib Axes
    """80 bins drawn as one filled step outline (ax.hist draws a patch per bin); on a log
    axis without minor ticks, whose labels cost most of the figure's time (measured)."""
    counts, edges = np.histogram(np.clip(values, *value_range), bins=80, range=value_range)
    ax.stairs(counts, edges, fill=True, color=colour, baseline=0.5 if log else 0)
    if log:
        from matplotlib.ticker import NullLocator

        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(NullLocator())
        ax.set_ylim(bottom=0.5)


def error_histogram_svg(signed_y: np.ndarray, delta_e: np.ndarray, *, de_mean: float,
                        de_p95: float) -> str:
    """Two histograms: per-pixel signed luminance error and per-pixel CIEDE2000."""
    import matplotlib
    from matplotlib.figure import Figure

    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(12.0, 2.8))
        ax_e, ax_de = fig.subplots(1, 2)
        y = np.asarray(signed_y, dtype=np.float64).ravel()
        limit = max(float(np.percentile(np.abs(y), 99.9)), 1e-9)
        _histogram(ax_e, y, (-limit, limit), "#5b6770", log=True)
        ax_e.axvline(0.0, color="black", lw=0.8)
        ax_e.axvline(float(y.mean()), color="#c0392b", lw=1.2, ls="--",
                     label=f"mean {y.mean():.3g}")
        ax_e.set_xlabel("Y(local \u2212 global) per pixel  (\u2212: local too dark)")
        ax_e.set_ylabel("pixels")
        ax_e.legend(frameon=False, loc="upper left")
        de = np.asarray(delta_e, dtype=np.float64).ravel()
        top = max(float(np.percentile(de, 99.9)), 1e-9)
        _histogram(ax_de, de, (0.0, top), "#7a5195")
        ax_de.axvline(de_mean, color="#c0392b", lw=1.2, ls="--", label=f"mean {de_mean:.3g}")
        ax_de.axvline(de_p95, color="#e67e22", lw=1.2, ls=":", label=f"p95 {de_p95:.3g}")
        ax_de.set_xlabel("CIEDE2000 per pixel")
        ax_de.set_ylabel("pixels")
        ax_de.legend(frameon=False)
        fig.tight_layout()
        return _svg(fig)


FRACTION_BARS = (("indirect_fraction", "interreflection (missing)", "#2b6cb0"),
                 ("shadow_leak_fraction", "shadow leak (extra)", "#c05621"),
                 ("ambient_fraction", "ambient (stand-in)", "#718096"))


def fractions_svg(names: Sequence[str], decompositions: Sequence[dict]) -> str:
    """Grouped horizontal bars: the energy fractions of every scene, in % of global."""
    import matplotlib
    from matplotlib.figure import Figure

    n = len(names)
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(12.0, 1.4 + 0.8 * n))
        ax = fig.subplots()
        height = 0.8 / len(FRACTION_BARS)
        for k, (key, label, colour) in enumerate(FRACTION_BARS):
            values = [100.0 * d.get(key, 0.0) for d in decompositions]
            positions = [i + (k - 1) * height for i in range(n)]
            ax.barh(positions, values, height=height, color=colour, label=label)
            for y, v in zip(positions, values):  # labels right of the bar, or of 0 if negative
                shown = 0.0 if abs(v) < 0.05 else v
                ax.annotate(f"{shown:.1f} %", (max(v, 0.0), y), xytext=(3, 0),
                            textcoords="offset points", va="center", fontsize=8)
        ax.set_yticks(range(n), list(names))
        ax.invert_yaxis()
        ax.set_xlabel("% of the global render's light (luminance)")
        ax.axvline(0, color="black", lw=0.8)
        # above the axes, where no bar can run into it
        ax.legend(frameon=False, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=3,
                  fontsize=8)
        every = [100.0 * d.get(key, 0.0) for d in decompositions for key, _, _ in FRACTION_BARS]
        ax.set_xlim(min(0.0, 1.2 * min(every)), max(1.0, 1.12 * max(every)))
        fig.tight_layout()
        return _svg(fig)


def ladder_svg(ladder: Sequence[dict]) -> str:
    """The ladder: each rung's relMSE against global and the share of light it misses."""
    import matplotlib
    from matplotlib.figure import Figure

    labels = [row["label"] for row in ladder]
    relmse = [row["relmse"] for row in ladder]
    missing = [100.0 * (row["missing_fraction"] or 0.0) for row in ladder]
    positions = range(len(ladder))
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(12.0, 0.9 + 0.32 * len(ladder)))
        ax_error, ax_missing = fig.subplots(1, 2, sharey=True)
        ax_error.barh(positions, relmse, color="#2b6cb0")
        for y, v in zip(positions, relmse):
            ax_error.annotate(f"{v:.3g}", (v, y), xytext=(3, 0), textcoords="offset points",
                              va="center", fontsize=8)
        ax_error.set_xlabel("relMSE against global (lower is better)")
        ax_error.set_xlim(0, 1.18 * max(max(relmse), 1e-9))
        colours = ["#c05621" if v < 0 else "#718096" for v in missing]
        ax_missing.barh(positions, missing, color=colours)
        for y, v in zip(positions, missing):
            ax_missing.annotate(f"{v:.1f} %", (max(v, 0.0), y), xytext=(3, 0),
                                textcoords="offset points", va="center", fontsize=8)
        ax_missing.axvline(0, color="black", lw=0.8)
        ax_missing.set_xlabel("% of the global light still missing (negative: too bright)")
        low, high = min(missing + [0.0]), max(missing + [1.0])
        ax_missing.set_xlim(1.25 * low if low < 0 else 0.0, 1.18 * high)
        ax_error.set_yticks(list(positions), labels)
        ax_error.invert_yaxis()
        fig.tight_layout()
        return _svg(fig)
