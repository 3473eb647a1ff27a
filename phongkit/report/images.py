"""Pictures for the report: linear radiance -> sRGB PNG, false-colour maps, colour bars, plots.

Numpy and matplotlib's colour maps only: everything here works on finished images; the
plots are SVG written by :mod:`phongkit.report.plots`.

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
from .plots import SMALL, Axes, Figure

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

#: Figure widths (SVG units; the page shows them at its width): 12 in at 72 per inch.
PLOT_WIDTH = 864.0


def _histogram(ax: Axes, values: np.ndarray, value_range: tuple[float, float], colour: str,
               *, log: bool = False) -> None:
    """80 bins drawn as one filled step outline; a log axis starts at half a pixel."""
    counts, edges = np.histogram(np.clip(values, *value_range), bins=80, range=value_range)
    ax.stairs(counts, edges, colour=colour, baseline=0.5 if log else 0.0)
    if log:
        ax.ylog, ax.ylim = True, (0.5, None)


def error_histogram_svg(signed_y: np.ndarray, delta_e: np.ndarray, *, de_mean: float,
                        de_p95: float) -> str:
    """Two histograms: per-pixel signed luminance error and per-pixel CIEDE2000."""
    fig = Figure(PLOT_WIDTH, 201.6, panels=2)
    ax_e, ax_de = fig.axes
    y = np.asarray(signed_y, dtype=np.float64).ravel()
    limit = max(float(np.percentile(np.abs(y), 99.9)), 1e-9)
    _histogram(ax_e, y, (-limit, limit), "#5b6770", log=True)
    ax_e.axvline(0.0)
    ax_e.axvline(float(y.mean()), colour="#c0392b", width=1.2, dash="--",
                 label=f"mean {format_tick(float(y.mean()))}")
    ax_e.xlabel = "Y(local \u2212 global) per pixel  (\u2212: local too dark)"
    ax_e.ylabel, ax_e.legend = "pixels", "upper left"
    de = np.asarray(delta_e, dtype=np.float64).ravel()
    top = max(float(np.percentile(de, 99.9)), 1e-9)
    _histogram(ax_de, de, (0.0, top), "#7a5195")
    ax_de.axvline(de_mean, colour="#c0392b", width=1.2, dash="--", label=f"mean {de_mean:.3g}")
    ax_de.axvline(de_p95, colour="#e67e22", width=1.2, dash=":", label=f"p95 {de_p95:.3g}")
    ax_de.xlabel, ax_de.ylabel, ax_de.legend = "CIEDE2000 per pixel", "pixels", "upper right"
    return fig.svg()


FRACTION_BARS = (("indirect_fraction", "interreflection (missing)", "#2b6cb0"),
                 ("shadow_leak_fraction", "shadow leak (extra)", "#c05621"),
                 ("ambient_fraction", "ambient (stand-in)", "#718096"))


def fractions_svg(names: Sequence[str], decompositions: Sequence[dict]) -> str:
    """Grouped horizontal bars: the energy fractions of every scene, in % of global."""
    n = len(names)
    fig = Figure(PLOT_WIDTH, 72.0 * (1.4 + 0.8 * n))
    ax = fig.axes[0]
    height = 0.8 / len(FRACTION_BARS)
    for k, (key, label, colour) in enumerate(FRACTION_BARS):
        values = [100.0 * d.get(key, 0.0) for d in decompositions]
        positions = [i + (k - 1) * height for i in range(n)]
        ax.barh(positions, values, height=height, colour=colour, label=label)
        for y, v in zip(positions, values):  # labels right of the bar, or of 0 if negative
            shown = 0.0 if abs(v) < 0.05 else v
            ax.annotate(f"{shown:.1f} %", max(v, 0.0), y)
    ax.yticks, ax.invert_y = list(enumerate(names)), True
    ax.xlabel = "% of the global render's light (luminance)"
    ax.axvline(0.0)
    ax.legend, ax.legend_size = "above", SMALL  # above the bars, where none can run into it
    every = [100.0 * d.get(key, 0.0) for d in decompositions for key, _, _ in FRACTION_BARS]
    ax.xlim = (min(0.0, 1.2 * min(every)), max(1.0, 1.12 * max(every)))
    return fig.svg()


def ladder_svg(ladder: Sequence[dict]) -> str:
    """The ladder: each rung's relMSE against global and the share of light it misses."""
    labels = [row["label"] for row in ladder]
    relmse = [row["relmse"] for row in ladder]
    missing = [100.0 * (row["missing_fraction"] or 0.0) for row in ladder]
    positions = list(range(len(ladder)))
    fig = Figure(PLOT_WIDTH, 72.0 * (0.9 + 0.32 * len(ladder)), panels=2, sharey=True)
    ax_error, ax_missing = fig.axes
    ax_error.barh(positions, relmse, colour="#2b6cb0")
    for y, v in zip(positions, relmse):
        ax_error.annotate(f"{v:.3g}", v, y)
    ax_error.xlabel = "relMSE against global (lower is better)"
    ax_error.xlim = (0.0, 1.18 * max(max(relmse), 1e-9))
    ax_error.yticks, ax_error.invert_y = list(zip(positions, labels)), True
    ax_missing.barh(positions, missing, colour=["#c05621" if v < 0 else "#718096"
                                                for v in missing])
    for y, v in zip(positions, missing):
        ax_missing.annotate(f"{v:.1f} %", max(v, 0.0), y)
    ax_missing.axvline(0.0)
    ax_missing.xlabel = "% of the global light still missing (negative: too bright)"
    low, high = min(missing + [0.0]), max(missing + [1.0])
    ax_missing.xlim = (1.25 * low if low < 0 else 0.0, 1.18 * high)
    return fig.svg()
