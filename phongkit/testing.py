"""Image assertions for tests: EXR comparisons with stated tolerances, and a z-test.

Two ways to compare an image under test (``actual``) with a ``reference``; both take
numpy arrays (HxWx3, or HxW gray), ``pk.Image`` / :class:`~phongkit.exr.ExrImage`
objects (anything with an ``.rgb`` array) or paths of EXR files. The metric is on R,
G, B; every other channel both images have (alpha, AOV layers) must agree to
:data:`OTHER_CHANNELS_FAIL` per pixel, and a layer only one of them has is a channel
mismatch unless ``ignore_extra_layers=True``::

    from phongkit.testing import assert_images_close, assert_unbiased

    assert_images_close(img, "ref.exr", metric="relmse", fail=1e-3, failpercent=0.5)
    assert_unbiased(img, ref_mean, ref_variance, spp=img.spp, reference_spp=4096)

:func:`assert_images_close` -- tolerances, OpenImageIO ``idiff`` semantics
==========================================================================

A **per-pixel** metric gives every pixel an error ``e(x, y)``. A pixel *fails* when
``e > fail``. The comparison is a **failure** when more than ``failpercent`` % of the
pixels fail, or when any pixel has ``e > hardfail``; otherwise it is a **warning** when
more than ``warnpercent`` % of the pixels have ``e > warn``, or any ``e > hardwarn``;
otherwise it passes. With the idiff defaults (``failpercent=0``, no ``hardfail``) one
pixel over ``fail`` fails the test. A **global** metric is one number for the whole
image, compared with ``fail`` (and ``warn``) as a threshold; ``failpercent`` and
``hardfail`` do not apply to it.

- ``abs`` (per-pixel, fails if e > T = 1e-06): e = max_c |x - r|
- ``rel`` (per-pixel, fails if e > T = 1e-06): e = max_c |x - r| / (|r| + 0.01)
- ``relmse`` (per-pixel, fails if e > T = 1e-06): e = mean_c (x - r)^2 / (r^2 + 0.01)
- ``mean_relmse`` (global, fails if v > T = 0.0001): v = mean((x - r)^2 / (r^2 + eps)),
  eps = 0.01
- ``mae`` (global, fails if v > T = 0.001): v = mean(|x - r|)
- ``rmse`` (global, fails if v > T = 0.001): v = sqrt(mean((x - r)^2))
- ``psnr`` (global, fails if v < T = 40 dB): v = 10 log10(1 / mean((srgb(x) -
  srgb(r))^2)), images clamped to [0, 1]
- ``flip`` (global, fails if v > T = 0.01): v = HDR-FLIP mean, exposures pinned to [-3,
  4] stops
- ``delta_e`` (global, fails if v > T = 1): v = CIEDE2000 of linear sRGB -> XYZ -> Lab
  (D65), both scaled by 1/P99(Y_ref)
- ``delta_e_p95`` (global, fails if v > T = 2.3): v = 95th percentile of the same
  per-pixel CIEDE2000

(``psnr`` is the one where higher is better: it fails *below* its threshold.) The
list is :data:`phongkit.metric_registry.METRICS` (a test holds this copy to it; the
epsilon is :data:`phongkit.metric_registry.RELMSE_EPS`); the global ones are computed by
:class:`phongkit.metrics.ImagePair` (docs/design.md 3.4), and only the metric asked for
is. The seven tolerances travel as one :class:`Tolerances` value (or as keywords). As
in idiff, a NaN matches a NaN and an infinity the same infinity; any other NaN or
infinite value in either image makes a failing pixel with infinite error (a global
metric then fails outright).

Which metric catches what (each case is in ``tests/test_testing.py``, on a 32x32 render
compared with its same-seed re-render): a uniform 1 % brightness change -- ``rel`` at
``fail=0.005, failpercent=10`` (every lit pixel is off by ~0.009; a 0.2 % change
passes); a moved highlight -- ``rel`` at ``fail=0.05, failpercent=2`` (a local change,
large where it happens); a missing shadow -- ``abs`` at ``fail=0.01, failpercent=1``, or
``mean_relmse`` at ``fail=1e-3``; a single hot pixel -- ``hardfail`` (``abs``,
``hardfail=1``: one pixel of 1024 is within any ``failpercent``); the noise of a Monte
Carlo render with another seed -- not a tolerance at all: :func:`assert_unbiased`.

On failure an :class:`ImagesDifferError` (an ``AssertionError``) says which metric, the
value against the threshold and how far over (the ratio, or the percentage of pixels
over ``fail`` against ``failpercent``), where the worst pixel is (x = column, y = row
from the top left, with both images' RGB there), and where ``actual.exr``,
``reference.exr`` and ``difference.exr`` were written: ``output_dir``, or a fresh
``phongkit-diff-*`` folder in the system's temporary directory. ``difference.exr`` holds
the signed difference ``actual - reference`` as RGB (tev's +/- view) and the layers
``abs`` (|a - r|), ``error`` (the metric's per-pixel map) and ``over_fail`` (1 where a
pixel fails). A warning is issued as an :class:`ImageWarning`.

:func:`assert_unbiased` -- noise without hand-tuned tolerances
==============================================================

Two Monte Carlo estimates of the same image differ by noise. Mitsuba 3's render tests
(docs/design.md 2) accept an image when, per pixel-channel, ``z = |a - r| / sqrt(var_a +
var_r)`` is small: two-sided p-values against the Sidak-corrected level ``1 - (1 -
alpha)^(1/n)`` (n pixel-channels, alpha 0.01), and at least 99.75 % of the
pixel-channels pass (:func:`phongkit.metrics.z_test`). ``var_r`` is the variance of the
reference's pixel means (e.g. a render's ``pk.Image.variance``, from its per-sample
second moments); ``var_a``
is given, or derived from the reference's noise: a render of ``spp`` samples has the
per-sample variance ``var_r * reference_spp`` divided by ``spp``. The variances are
floored at Mitsuba's ``1e-4 / spp`` (a per-sample variance of 1e-4) so pixels whose
passes happened to agree do not fail on a tiny difference. The test assumes
independent pixels (phongkit renders with a box filter) and an actual image rendered
with other seeds than the reference's passes.

Measured in ``tests/test_testing.py`` (16x16x3 = 768 pixel-channels, alpha 0.01): on pure
Gaussian noise with exact variances Mitsuba's rule fails 0 of 400 seeds; the plain Sidak
rule (``pass_fraction=1``: every pixel-channel must pass) fails 0.65 % of 2000 seeds,
i.e. its family-wise rate alpha = 1 % as designed; with the reference's variance
estimated from 32 independent passes Mitsuba's
rule fails 0.2 % of 1000 seeds. A uniform 5 % bias on noise of relative standard
deviation 1 per sample is caught in 20 of 20 seeds at 2048 spp, 11 of 20 at 1024 and 0
of 20 at 512: below that the bias hides in the noise. On the bundled Cornell box
(``direct``, 16x16, reference 32 x 256 spp) re-renders at 64 spp with other seeds pass
and the same renders 5 % brighter fail. Path-traced ``global`` images are heavy-tailed
(rare bright paths): on 16x16 images, where 99.75 % allows a single failing
pixel-channel, use ``pass_fraction=0.99`` and >= 1024 spp (see
``tests/test_references.py`` for the measurements).

Determinism and variants
========================

The same scene, technique, spp, seed and variant give bit-identical pixels, render
after render and process after process (tested for all four techniques):
``mi.render`` seeds its sampler from ``seed`` and the pixel index alone, and the
kernels are the same. **Between variants** the pixels change: ``llvm_ad_rgb`` (CPU)
and ``cuda_ad_rgb`` (GPU, OptiX ray tracing) round floats differently (fused
multiply-adds, approximate reciprocals and transcendentals, a different ray-triangle
test), so a sample can hit an edge in one and miss it in the other; and the two
backends' samplers need not draw the same random numbers. ``scalar_rgb`` differs again.
The images are estimates of the same integral, so they agree statistically, not
bitwise. References therefore record the variant that made them (header attribute
``phongkit:variant``), and the pytest plugin (:mod:`phongkit.pytest_plugin`) decides:

- a reference with a ``variance`` layer (a Monte Carlo reference) is compared with
  :func:`assert_unbiased` in any variant -- the statistical test is valid across them;
- a reference without one (a deterministic render, compared with tight tolerances) is
  compared only in the variant that made it; in another variant the test is
  **skipped** with a message saying which variant made it and how to regenerate it.
  Bitwise equality is not even promised within a variant across machines (another CPU
  architecture can round differently), which is why those tolerances are small but
  not zero.
"""

from __future__ import annotations

import math
import os
import tempfile
import textwrap
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Union

import numpy as np

from phongkit import metric_registry, metrics
from phongkit.errors import ImageMismatchError, PhongkitError, check_same_shape
from phongkit.exr import read_exr, write_exr

__all__ = [
    "IDIFF_WARN",
    "OTHER_CHANNELS_FAIL",
    "ImageComparison",
    "ImageWarning",
    "ImagesDifferError",
    "UnbiasedResult",
    "assert_images_close",
    "assert_unbiased",
    "Tolerances",
    "compare_images",
    "diff_images",
    "load_image",
    "resolve_metric",
    "unbiased_test",
]

ImageLike = Union[np.ndarray, str, os.PathLike, object]

#: idiff's default warn threshold, which ``phongkit diff`` (:meth:`Tolerances.like_idiff`)
#: applies to the per-pixel metrics.
IDIFF_WARN = 1e-6

#: Channels other than R, G, B (alpha, AOV layers) that both images have must agree to
#: this per pixel, |a - r| <= 1e-6 (idiff's default fail): the metrics are on R, G, B.
OTHER_CHANNELS_FAIL = 1e-6


class ImagesDifferError(AssertionError):
    """An image assertion failed; ``.result`` holds the comparison and ``.files`` the
    EXRs written for inspection (name -> path)."""

    def __init__(self, message: str, result: object, files: Mapping[str, Path]) -> None:
        super().__init__(message)
        self.result = result
        self.files = dict(files)


class ImageWarning(UserWarning):
    """An image comparison crossed its warning threshold but not its failure one."""


# ------------------------------------------------------------------------ tolerances


def _check_threshold(value: float | None, name: str, *, allow_none: bool = True) -> None:
    if value is None:
        if not allow_none:
            raise PhongkitError(f"{name} must be a number")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise PhongkitError(f"{name} must be a number, got {value!r}")
    if math.isnan(value) or value < 0:
        raise PhongkitError(f"{name} must be >= 0, got {value}")


@dataclass(frozen=True)
class Tolerances:
    """The metric and thresholds of an image comparison (module docstring: idiff's rule).

    ``fail=None`` takes the metric's default (its ``fail`` in
    :mod:`phongkit.metric_registry`); ``warn``, ``hardfail`` and ``hardwarn`` None switch
    those checks off. :meth:`checked` resolves the metric and the default and validates
    everything; every function of this module that takes the seven keywords builds one
    of these with :meth:`of`.

    Parameters
    ----------
    metric
        A metric's name or alias (:data:`phongkit.metric_registry.METRICS`).
    fail
        A pixel fails when its error is over it (a global metric: the image fails; for
        ``psnr``, below it). ``None``: the metric's default.
    failpercent
        The comparison fails when more than this % of the pixels fail.
    hardfail
        The comparison fails when any pixel's error is over it.
    warn, warnpercent, hardwarn
        The same, for a warning.
    """

    metric: str = "relmse"
    fail: float | None = None
    failpercent: float = 0.0
    hardfail: float | None = None
    warn: float | None = None
    warnpercent: float = 0.0
    hardwarn: float | None = None

    @classmethod
    def of(cls, tolerances: Tolerances | None = None, **keywords: object) -> Tolerances:
        """``tolerances`` (default: the defaults) with ``keywords`` replacing fields."""
        base = tolerances if tolerances is not None else cls()
        if not isinstance(base, Tolerances):
            raise PhongkitError(f"tolerances must be a Tolerances, got {type(base).__name__}")
        unknown = sorted(set(keywords) - {f.name for f in fields(cls)})
        if unknown:
            raise TypeError(f"unknown tolerance keywords {unknown}; the tolerances are "
                            f"{[f.name for f in fields(cls)]}")
        return replace(base, **keywords)

    @property
    def definition(self) -> metric_registry.Metric:
        """The metric's record."""
        return metric_registry.resolve(self.metric)

    def checked(self) -> Tolerances:
        """The metric by its name, ``fail`` filled in, every value validated."""
        m = self.definition
        tol = replace(self, metric=m.name, fail=m.fail if self.fail is None else self.fail)
        for f in fields(tol)[1:]:
            _check_threshold(getattr(tol, f.name), f.name, allow_none=f.name != "fail")
        if not 0 <= tol.failpercent <= 100 or not 0 <= tol.warnpercent <= 100:
            raise PhongkitError("failpercent and warnpercent are percentages in [0, 100], got "
                                f"{tol.failpercent} and {tol.warnpercent}")
        if m.is_global and (tol.failpercent or tol.warnpercent or tol.hardfail is not None
                            or tol.hardwarn is not None):
            per_pixel = [n for n, x in metric_registry.METRICS.items() if not x.is_global]
            raise PhongkitError(f"{m.name} is a global metric (one number per image): "
                                "failpercent, warnpercent, hardfail and hardwarn apply to "
                                f"the per-pixel metrics {', '.join(per_pixel)}")
        return tol

    def like_idiff(self) -> Tolerances:
        """With idiff's warn default (:data:`IDIFF_WARN`) for a per-pixel metric whose
        ``warn`` is None: what ``phongkit diff`` compares with."""
        if self.warn is None and not self.definition.is_global:
            return replace(self, warn=IDIFF_WARN)
        return self


# ---------------------------------------------------------------------------- inputs


@dataclass
class _Loaded:
    """An input image: RGB float64 HxWx3, its metadata, its AOVs as loaded, every other
    channel by name (HxW), and the EXR's own channels (None unless it was a file)."""

    rgb: np.ndarray
    meta: dict[str, object]
    aovs: dict
    others: dict[str, np.ndarray] | None  # None: a bare array, which has no layers
    base_channels: tuple[str, ...] | None
    name: str


def _other_channels(aovs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every channel other than R, G, B, by its EXR name: ``foo.R``, ``foo.Y``, ``A``."""
    out: dict[str, np.ndarray] = {}
    for name, arr in aovs.items():
        arr = np.asarray(arr)
        if arr.ndim == 3 and arr.shape[2] == 3:
            out.update({f"{name}.{c}": arr[:, :, i] for i, c in enumerate("RGB")})
        elif arr.ndim == 2:
            out[name] = arr
    return out


def _load(value: ImageLike, what: str) -> _Loaded:
    meta: dict[str, object] = {}
    aovs: dict = {}
    channels: tuple[str, ...] | None = None
    if isinstance(value, (str, os.PathLike)):
        value = read_exr(value)
    if hasattr(value, "rgb"):
        rgb = value.rgb
        if hasattr(value, "metadata"):  # pk.Image
            meta = dict(value.metadata)
        elif hasattr(value, "attributes"):  # ExrImage
            meta = dict(value.attributes)
            if getattr(value, "path", None) is not None:
                meta["path"] = str(value.path)
            channels = tuple(getattr(value, "channels", ())) or None
        aovs = dict(getattr(value, "aovs", {}) or {})
    else:
        rgb = value
    try:
        arr = np.asarray(rgb)
    except Exception as exc:  # ragged lists and the like
        raise PhongkitError(f"{what} is not an image: {exc}") from None
    if arr.dtype.kind not in "biuf":
        raise PhongkitError(f"{what} must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ImageMismatchError(f"{what} must be an HxWx3 RGB (or HxW gray) image, got shape "
                                 f"{arr.shape}")
    if arr.size == 0:
        raise PhongkitError(f"{what} is empty (shape {arr.shape})")
    base = None if channels is None else tuple(c for c in channels if "." not in c)
    name = f"{what.split()[0]} ({meta.get('path', type(value).__name__)})"
    others = _other_channels(aovs) if hasattr(value, "rgb") else None
    return _Loaded(arr.astype(np.float64), meta, aovs, others, base, name)


def load_image(value: ImageLike,
               what: str = "image") -> tuple[np.ndarray, dict[str, object], dict]:
    """(rgb float64 HxWx3, metadata, aovs) of an array, an image object or an EXR path.

    Parameters
    ----------
    value
        An array (an HxW gray array becomes HxWx3), a ``pk.Image`` / ``ExrImage`` or an
        EXR path.
    what
        Names the image in error messages.

    Returns
    -------
    tuple[numpy.ndarray, dict, dict]
        The RGB pixels, the image's metadata and its AOVs by name.

    Raises
    ------
    PhongkitError
        An unreadable file (:class:`~phongkit.errors.ExrFileError`) or a value that is
        not an image.
    """
    loaded = _load(value, what)
    return loaded.rgb, loaded.meta, loaded.aovs


def _check_channels(a: _Loaded, r: _Loaded, ignore_extra_layers: bool) -> list[str]:
    """The channels besides R, G, B both images have; ImageMismatchError if the images
    themselves (gray or RGB, alpha) differ, or if a layer is in one only (unless
    ignored)."""
    check_same_shape(a.rgb, r.rgb, names=(a.name, r.name))
    if a.base_channels is not None and r.base_channels is not None \
            and a.base_channels != r.base_channels:
        raise ImageMismatchError(
            f"channel mismatch: {a.name} has {', '.join(a.base_channels) or 'none'} but "
            f"{r.name} has {', '.join(r.base_channels) or 'none'}; compare images with "
            "the same channels")
    if a.others is None or r.others is None:  # an array: only R, G, B to compare
        return []
    for one, other in ((a, r), (r, a)):
        extra = [c for c in one.others if c not in other.others]
        if extra and not ignore_extra_layers:
            raise ImageMismatchError(
                f"channel mismatch: {one.name} has {_layer_list(extra)} but {other.name} has "
                "not; compare images with the same layers, or ignore the extra ones "
                "(ignore_extra_layers=True, phongkit diff --ignore-extra-layers)")
    return [c for c in a.others if c in r.others]


def _layer_list(channels: list[str]) -> str:
    """``["foo.R", "foo.G", "A"]`` -> ``"layer foo (R, G), channel A"``."""
    layers: dict[str, list[str]] = {}
    for c in channels:
        layer, _, suffix = c.rpartition(".")
        layers.setdefault(layer, []).append(suffix)
    return ", ".join(f"layer {layer} ({', '.join(s)})" if layer else
                     f"channel {', '.join(s)}" for layer, s in layers.items())


def resolve_metric(metric: str) -> str:
    """A metric name or alias (``psnr_db``, ``ciede2000``, ...) -> its name in
    :data:`phongkit.metric_registry.METRICS`.

    Parameters
    ----------
    metric
        A metric's name or one of its aliases.

    Returns
    -------
    str
        The metric's name.

    Raises
    ------
    PhongkitError
        An unknown metric (the message lists the known ones).
    """
    return metric_registry.resolve(metric).name


# ------------------------------------------------------------------ per-pixel errors


def _mismatched_nonfinite(a: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    """Where a NaN or infinite value is not matched by the same in the other image
    (idiff: NaN matches NaN, +inf matches +inf), any channel; None if all is finite."""
    finite_a, finite_r = np.isfinite(a), np.isfinite(r)
    if finite_a.all() and finite_r.all():
        return None
    same = (a == r) | (np.isnan(a) & np.isnan(r))
    bad = (~finite_a | ~finite_r) & ~same
    return bad.any(axis=-1) if bad.ndim == 3 else bad


def _zero_nonfinite(arr: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(arr), arr, 0.0)


def _other_channel_reasons(a: _Loaded, r: _Loaded, shared: list[str]) -> list[str]:
    """One sentence per shared non-RGB channel that differs by more than
    :data:`OTHER_CHANNELS_FAIL` somewhere (NaN matches NaN, inf matches inf)."""
    reasons = []
    for name in shared:
        ca = np.asarray(a.others[name], dtype=np.float64)
        cr = np.asarray(r.others[name], dtype=np.float64)
        bad = _mismatched_nonfinite(ca, cr)
        with np.errstate(invalid="ignore"):
            err = np.abs(_zero_nonfinite(ca) - _zero_nonfinite(cr))
        if bad is not None:
            err[bad] = np.inf
        worst = float(err.max())
        if worst > OTHER_CHANNELS_FAIL:
            y, x = np.unravel_index(int(np.argmax(err)), err.shape)
            what = "alpha" if name == "A" else f"channel {name}"
            reasons.append(f"{what} differs: max |a - r| = {worst:.4g} > "
                           f"{OTHER_CHANNELS_FAIL:g} at (x={x}, y={y})")
    return reasons


# ------------------------------------------------------------------------- comparison


@dataclass
class ImageComparison:
    """The outcome of :func:`compare_images` (nothing raised, nothing written yet).

    ``verdict`` is ``"ok"``, ``"warning"`` or ``"failure"`` and ``reasons`` says why (one
    sentence per crossed threshold). For a per-pixel metric ``value`` is the largest
    pixel error; for a global one the metric's value. ``fail``, ``failpercent``, ... are
    those of ``tolerances``.
    """

    tolerances: Tolerances
    value: float
    n_pixels: int
    n_over_fail: int
    n_over_warn: int
    n_nonfinite: int
    worst_xy: tuple[int, int]
    worst_error: float
    worst_actual: tuple[float, float, float]
    worst_reference: tuple[float, float, float]
    verdict: str = "ok"
    reasons: list[str] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)
    error_map: np.ndarray = field(default=None, repr=False, compare=False)
    actual: np.ndarray = field(default=None, repr=False, compare=False)
    reference: np.ndarray = field(default=None, repr=False, compare=False)
    #: the images (non-finite pixels set to 0), every metric computed on demand and
    #: FLIP and CIEDE2000 at most once.
    pair: metrics.ImagePair | None = field(default=None, repr=False, compare=False)

    metric = property(lambda self: self.tolerances.metric)
    fail = property(lambda self: self.tolerances.fail)
    failpercent = property(lambda self: self.tolerances.failpercent)
    hardfail = property(lambda self: self.tolerances.hardfail)
    warn = property(lambda self: self.tolerances.warn)
    warnpercent = property(lambda self: self.tolerances.warnpercent)
    hardwarn = property(lambda self: self.tolerances.hardwarn)

    @property
    def definition(self) -> metric_registry.Metric:
        return self.tolerances.definition

    @property
    def kind(self) -> str:
        """``"per-pixel"`` or ``"global"``."""
        return self.definition.kind

    @property
    def percent_over_fail(self) -> float:
        return 100.0 * self.n_over_fail / self.n_pixels

    @property
    def percent_over_warn(self) -> float:
        return 100.0 * self.n_over_warn / self.n_pixels

    @property
    def passed(self) -> bool:
        """True unless the verdict is a failure (a warning passes)."""
        return self.verdict != "failure"

    def values(self, *, costly: bool = False) -> list[tuple[metric_registry.Metric,
                                                            float | None]]:
        """Every global metric of the images: (record, value, None when not finite).

        The costly ones (HDR-FLIP, CIEDE2000) only with ``costly=True`` or when they are
        this comparison's metric; nothing when a pixel is NaN or infinite in one image
        only."""
        if self.n_nonfinite or self.pair is None:
            return []
        out = []
        for m in metric_registry.METRICS.values():
            if m.is_global and (costly or not m.costly or m is self.definition):
                v = float(m.value(self.pair))
                out.append((m, v if math.isfinite(v) else None))
        return out

    def worst_pixel_text(self) -> str:
        x, y = self.worst_xy
        fmt = ", ".join
        return (f"worst pixel (x={x}, y={y}): {self.metric} error {self.worst_error:.4g}; "
                f"actual ({fmt(f'{v:.5g}' for v in self.worst_actual)}) vs reference "
                f"({fmt(f'{v:.5g}' for v in self.worst_reference)})")

    def message(self) -> str:
        """The multi-line text an assertion shows."""
        height, width = self.actual.shape[:2] if self.actual is not None else (0, 0)
        head = {"failure": "images differ", "warning": "images differ (warning)",
                "ok": "images match"}[self.verdict]
        lines = [f"{head}: metric {self.metric} ({self.kind}), {width}x{height} pixels"]
        lines += [f"  {reason}" for reason in self.reasons]
        if self.n_nonfinite:
            lines.append(f"  {self.n_nonfinite} pixels are NaN or infinite in one of the images")
        lines.append(f"  {self.worst_pixel_text()}")
        if self.pair is not None and self.n_nonfinite == 0:
            lines.append(f"  mean relMSE {self.pair.relmse():.4g}, "
                         f"max |a - r| {self.pair.max_abs_map().max():.4g}, "
                         f"mean actual / mean reference "
                         f"{_ratio(self.pair.x.mean(), self.pair.r.mean()):.4g}")
        if self.files:
            folder = Path(next(iter(self.files.values()))).parent
            names = ", ".join(Path(p).name for p in self.files.values())
            lines.append(f"  wrote {names} in {folder}")
        return "\n".join(lines)


def _ratio(a: float, b: float) -> float:
    return a / b if b != 0 else (1.0 if a == 0 else math.inf)


def _over(value: float, threshold: float, higher_is_better: bool = False) -> str:
    """``"3.2x the threshold"`` / ``"by 1.5 dB"``."""
    if higher_is_better:
        return f"{threshold - value:.3g} dB below it"
    if threshold == 0:
        return "threshold is 0"
    return f"{value / threshold:.3g}x the threshold"


def compare_images(
    actual: ImageLike,
    reference: ImageLike,
    tolerances: Tolerances | None = None,
    *,
    ignore_extra_layers: bool = False,
    **keywords: object,
) -> ImageComparison:
    """Compare ``actual`` with ``reference`` (module docstring: the metrics and the rule).

    Only the metric asked for is computed.

    Parameters
    ----------
    actual, reference
        Arrays, ``pk.Image`` / ``ExrImage`` objects or EXR paths.
    tolerances
        A :class:`Tolerances`.
    ignore_extra_layers
        Layers (AOVs) that only one image has are ignored instead of being a channel
        mismatch. The channels both have besides R, G, B must agree to
        :data:`OTHER_CHANNELS_FAIL`.
    **keywords
        ``metric``, ``fail``, ``failpercent``, ``hardfail``, ``warn``, ``warnpercent``
        and ``hardwarn`` replace the fields of ``tolerances``
        (``compare_images(a, r, metric="abs", fail=1e-3)``).

    Returns
    -------
    ImageComparison
        The verdict, its reasons and the error map.

    Raises
    ------
    PhongkitError
        Only for bad input: :class:`~phongkit.errors.ExrFileError` for an unreadable
        file, :class:`~phongkit.errors.ImageMismatchError` for different sizes or
        channels, :class:`~phongkit.errors.PhongkitError` for bad arguments.
    """
    tol = Tolerances.of(tolerances, **keywords).checked()
    a, r = _load(actual, "actual image"), _load(reference, "reference image")
    shared = _check_channels(a, r, ignore_extra_layers)
    result = _measure(tol, a.rgb, r.rgb)
    if result.definition.is_global:
        _judge_global(result)
    else:
        _judge_per_pixel(result)
    reasons = _other_channel_reasons(a, r, shared)
    if reasons:
        result.verdict = "failure"
        result.reasons += reasons
    return result


def _measure(tol: Tolerances, a: np.ndarray, r: np.ndarray) -> ImageComparison:
    """The error map, its worst pixel and the counts over the thresholds (no verdict)."""
    bad = _mismatched_nonfinite(a, r)
    if bad is None:
        pair = metrics.ImagePair(a, r)
        bad = np.zeros(a.shape[:2], dtype=bool)
    else:  # matched and unmatched NaN/inf set to 0; the unmatched get infinite error
        pair = metrics.ImagePair(_zero_nonfinite(a), _zero_nonfinite(r))
    m = tol.definition
    err = np.where(bad, np.inf, m.error_map(pair))
    y, x = np.unravel_index(int(np.argmax(err)), err.shape)
    result = ImageComparison(
        tolerances=tol, value=float(err.max()), n_pixels=int(err.size),
        n_over_fail=int((err > tol.fail).sum()),
        n_over_warn=int((err > tol.warn).sum()) if tol.warn is not None else 0,
        n_nonfinite=int(bad.sum()), worst_xy=(int(x), int(y)), worst_error=float(err[y, x]),
        worst_actual=tuple(float(v) for v in a[y, x]),
        worst_reference=tuple(float(v) for v in r[y, x]),
        error_map=err.astype(np.float32), actual=a, reference=r, pair=pair,
    )
    if m.is_global:
        result.value = math.nan if bad.any() else float(m.value(pair))
    return result


def _judge_global(result: ImageComparison) -> None:
    """A global metric's verdict: its one value against fail and warn."""
    name, value, fail, warn = result.metric, result.value, result.fail, result.warn
    higher, unit = result.definition.higher_is_better, result.definition.unit
    if math.isnan(value):
        result.verdict = "failure"
        result.reasons.append(f"{name} is undefined: the images have non-finite pixels")
        return
    crossed = (lambda t: value < t) if higher else (lambda t: value > t)
    sign = "<" if higher else ">"
    if crossed(fail):
        result.verdict = "failure"
        result.reasons.append(f"{name} = {value:.4g}{unit} {sign} fail {fail:.4g}{unit} "
                              f"({_over(value, fail, higher)})")
    elif warn is not None and crossed(warn):
        result.verdict = "warning"
        result.reasons.append(f"{name} = {value:.4g}{unit} {sign} warn {warn:.4g}{unit} "
                              f"({_over(value, warn, higher)})")
    else:
        result.reasons.append(f"{name} = {value:.4g}{unit} (fails if {sign} {fail:.4g}{unit})")


def _judge_per_pixel(result: ImageComparison) -> None:
    """A per-pixel metric's verdict, by idiff's rules (module docstring)."""
    name, maxerr, n_pixels, tol = result.metric, result.value, result.n_pixels, result.tolerances
    n_over_fail, n_over_warn = result.n_over_fail, result.n_over_warn
    pct = result.percent_over_fail
    if n_over_fail and pct > tol.failpercent:
        result.verdict = "failure"
        result.reasons.append(
            f"{n_over_fail} of {n_pixels} pixels ({pct:.3g} %) have {name} error > fail "
            f"{tol.fail:.4g}, more than failpercent {tol.failpercent:.3g} %; the largest is "
            f"{maxerr:.4g} ({_over(maxerr, tol.fail)})")
    if tol.hardfail is not None and maxerr > tol.hardfail:
        result.verdict = "failure"
        result.reasons.append(f"a pixel has {name} error {maxerr:.4g} > hardfail "
                              f"{tol.hardfail:.4g} ({_over(maxerr, tol.hardfail)})")
    if result.verdict != "failure":
        if tol.warn is not None and n_over_warn and result.percent_over_warn > tol.warnpercent:
            result.verdict = "warning"
            result.reasons.append(
                f"{n_over_warn} of {n_pixels} pixels ({result.percent_over_warn:.3g} %) have "
                f"{name} error > warn {tol.warn:.4g}, more than warnpercent "
                f"{tol.warnpercent:.3g} %")
        if tol.hardwarn is not None and maxerr > tol.hardwarn:
            result.verdict = "warning"
            result.reasons.append(f"a pixel has {name} error {maxerr:.4g} > hardwarn "
                                  f"{tol.hardwarn:.4g}")
    if result.verdict == "ok":
        result.reasons.append(f"{n_over_fail} of {n_pixels} pixels ({pct:.3g} %) over fail "
                              f"{tol.fail:.4g} (failpercent {tol.failpercent:.3g} %); largest "
                              f"error {maxerr:.4g}")


def diff_images(reference: ImageLike, test: ImageLike, tolerances: Tolerances | None = None,
                *, ignore_extra_layers: bool = False) -> ImageComparison:
    """What ``phongkit diff REFERENCE TEST`` decides: :func:`compare_images` of ``test``
    against ``reference`` with idiff's warn default (:meth:`Tolerances.like_idiff`).

    Parameters
    ----------
    reference, test
        Arrays, ``pk.Image`` / ``ExrImage`` objects or EXR paths (idiff's order).
    tolerances
        A :class:`Tolerances` (default: the defaults).
    ignore_extra_layers
        As in :func:`compare_images`.

    Returns
    -------
    ImageComparison
        The verdict, its reasons and the error map.

    Raises
    ------
    PhongkitError
        For bad input, as :func:`compare_images`.
    """
    tol = Tolerances.of(tolerances).like_idiff()
    return compare_images(test, reference, tol, ignore_extra_layers=ignore_extra_layers)


def _output_folder(output_dir: str | os.PathLike | None) -> Path:
    if output_dir is None:
        return Path(tempfile.mkdtemp(prefix="phongkit-diff-"))
    folder = Path(output_dir)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_difference_images(
    result: ImageComparison, output_dir: str | os.PathLike | None = None
) -> dict[str, Path]:
    """Write ``actual.exr``, ``reference.exr`` and ``difference.exr`` of a comparison.

    Parameters
    ----------
    result
        A comparison from :func:`compare_images`.
    output_dir
        The folder to write into; ``None`` makes a ``phongkit-diff-*`` folder in the
        temporary directory.

    Returns
    -------
    dict[str, Path]
        Name -> path; also recorded in ``result.files``.
    """
    folder = _output_folder(output_dir)
    a, r = result.actual, result.reference
    with np.errstate(invalid="ignore"):
        signed = np.nan_to_num(a - r, nan=0.0, posinf=0.0, neginf=0.0)
    error = np.nan_to_num(result.error_map, posinf=np.finfo(np.float32).max)
    over = (result.error_map > result.fail).astype(np.float32)
    attrs = {"metric": result.metric, "fail": float(result.fail), "verdict": result.verdict}
    files = {
        "actual": write_exr(folder / "actual.exr", np.nan_to_num(a), attributes=attrs),
        "reference": write_exr(folder / "reference.exr", np.nan_to_num(r), attributes=attrs),
        "difference": write_exr(folder / "difference.exr", signed,
                                aovs={"abs": np.abs(signed), "error": error,
                                      "over_fail": over}, attributes=attrs),
    }
    result.files.update(files)
    return files


def assert_images_close(
    actual: ImageLike,
    reference: ImageLike,
    tolerances: Tolerances | None = None,
    *,
    output_dir: str | os.PathLike | None = None,
    ignore_extra_layers: bool = False,
    **keywords: object,
) -> ImageComparison:
    """Assert that ``actual`` matches ``reference`` within tolerances (idiff semantics).

    Passes silently, issues an :class:`ImageWarning` on a warning, and on failure writes
    the actual, reference and difference EXRs and raises :class:`ImagesDifferError`.

    Parameters
    ----------
    actual, reference, tolerances, ignore_extra_layers, **keywords
        As in :func:`compare_images` (a :class:`Tolerances` or its seven keywords:
        ``assert_images_close(img, ref, metric="rel", fail=0.005)``).
    output_dir
        Where the EXRs go on failure (else a temporary folder).

    Returns
    -------
    ImageComparison
        When it passes.

    Raises
    ------
    ImagesDifferError
        On failure; its message says which metric, by how much, where the worst pixel
        is and where the files are.
    PhongkitError
        For bad input, as :func:`compare_images`.
    """
    __tracebackhide__ = True
    result = compare_images(actual, reference, tolerances,
                            ignore_extra_layers=ignore_extra_layers, **keywords)
    if result.verdict == "failure":
        files = write_difference_images(result, output_dir)
        raise ImagesDifferError(result.message(), result, files)
    if result.verdict == "warning":
        warnings.warn(result.message(), ImageWarning, stacklevel=2)
    return result


# ------------------------------------------------------------------------ z-test


@dataclass
class UnbiasedResult:
    """The outcome of :func:`unbiased_test`: Mitsuba's z-test rule and where it failed."""

    passed: bool
    fraction_passed: float
    pass_fraction: float
    alpha: float
    significance: float
    z_critical: float
    n: int
    n_failed: int
    worst_z: float
    worst_xyc: tuple[int, int, int]
    worst_actual: float
    worst_reference: float
    worst_sd: float
    mean_ratio: float
    spp: int | None
    reference_spp: int | None
    min_var: float
    files: dict[str, Path] = field(default_factory=dict)
    z_map: np.ndarray = field(default=None, repr=False, compare=False)
    actual: np.ndarray = field(default=None, repr=False, compare=False)
    reference: np.ndarray = field(default=None, repr=False, compare=False)

    def message(self) -> str:
        x, y, c = self.worst_xyc
        head = ("images agree within their noise" if self.passed else
                "images differ more than their noise explains (bias?)")
        lines = [
            f"{head}: z-test, alpha {self.alpha:g} with Sidak correction over {self.n} "
            f"pixel-channels (per-test level {self.significance:.3g}, i.e. z > "
            f"{self.z_critical:.3g} fails)",
            f"  {self.n_failed} of {self.n} pixel-channels fail "
            f"({100 * (1 - self.fraction_passed):.3g} %); at most "
            f"{100 * (1 - self.pass_fraction):.3g} % may",
            f"  worst z = {self.worst_z:.4g} at pixel (x={x}, y={y}) channel {'RGB'[c]}: "
            f"actual {self.worst_actual:.5g} vs reference {self.worst_reference:.5g} "
            f"(sd of the difference {self.worst_sd:.3g})",
            f"  mean actual / mean reference = {self.mean_ratio:.4g}; " + (
                f"spp {self.spp}, reference spp {self.reference_spp}"
                if self.spp and self.reference_spp else "variances given") +
            f", variance floor {self.min_var:.3g}",
        ]
        if self.files:
            folder = Path(next(iter(self.files.values()))).parent
            names = ", ".join(Path(p).name for p in self.files.values())
            lines.append(f"  wrote {names} in {folder}")
        return "\n".join(lines)


def _spp_of(value: object, meta: Mapping[str, object]) -> int | None:
    spp = getattr(value, "spp", None) if not isinstance(value, (str, os.PathLike)) else None
    if spp is None:
        spp = meta.get("spp")
    return int(spp) if spp is not None else None


def unbiased_test(
    actual: ImageLike,
    reference: ImageLike,
    reference_variance: np.ndarray | float | None = None,
    *,
    spp: int | None = None,
    reference_spp: int | None = None,
    actual_variance: np.ndarray | float | None = None,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    min_var: float | None = None,
) -> UnbiasedResult:
    """Mitsuba's per-pixel z-test of two Monte Carlo estimates; returns, never raises
    for a failed test.

    Parameters
    ----------
    actual, reference, reference_variance, spp, reference_spp, actual_variance
        As in :func:`assert_unbiased`.
    alpha, pass_fraction, min_var
        As in :func:`assert_unbiased`.

    Returns
    -------
    UnbiasedResult
        Whether it passed, and where it failed.

    Raises
    ------
    PhongkitError
        For bad input: no reference variance, no way to know the actual's noise, a
        ``spp`` that is not a positive integer, images of different sizes.
    """
    loaded_a, loaded_r = _load(actual, "actual image"), _load(reference, "reference image")
    check_same_shape(loaded_a.rgb, loaded_r.rgb, names=(loaded_a.name, loaded_r.name))
    (a, meta_a), (r, meta_r) = (loaded_a.rgb, loaded_a.meta), (loaded_r.rgb, loaded_r.meta)
    aovs_r = loaded_r.aovs
    if reference_variance is None:
        if "variance" not in aovs_r:
            raise PhongkitError("assert_unbiased needs the reference's variance: pass "
                                "reference_variance=, or a reference EXR with a 'variance' "
                                "layer")
        reference_variance = aovs_r["variance"]
    var_r = np.asarray(reference_variance, dtype=np.float64)
    if var_r.ndim == 2 and a.ndim == 3:
        var_r = np.repeat(var_r[:, :, None], 3, axis=2)
    spp = spp if spp is not None else _spp_of(actual, meta_a)
    reference_spp = reference_spp if reference_spp is not None else _spp_of(reference, meta_r)
    for value, label in ((spp, "spp"), (reference_spp, "reference_spp")):
        if value is not None and (isinstance(value, bool) or int(value) != value or value <= 0):
            raise PhongkitError(f"{label} must be a positive integer, got {value!r}")
    if actual_variance is None:
        if spp is None or reference_spp is None:
            raise PhongkitError(
                "assert_unbiased needs the actual image's noise: pass actual_variance=, or "
                "spp= (the actual's samples per pixel) and reference_spp= (the reference's, "
                "read from pk.Image / the EXR's phongkit:spp when available)")
        actual_variance = var_r * (reference_spp / spp)
    if min_var is None:
        min_var = metrics.MIN_SAMPLE_VARIANCE / spp if spp else 1e-8
    z = metrics.z_test(a, r, actual_variance, var_r, alpha=alpha, pass_fraction=pass_fraction,
                       min_var=min_var)
    var_total = (np.broadcast_to(np.asarray(actual_variance, dtype=np.float64), a.shape)
                 + np.broadcast_to(var_r, a.shape))
    y, x, c = np.unravel_index(int(np.argmax(z.z_map)), z.z_map.shape)
    n_failed = int(round((1.0 - z.fraction_passed) * z.n))
    return UnbiasedResult(
        passed=z.passed, fraction_passed=z.fraction_passed, pass_fraction=pass_fraction,
        alpha=alpha, significance=z.significance,
        z_critical=metrics.tail_isf(z.significance / 2), n=z.n, n_failed=n_failed,
        worst_z=float(z.z_map[y, x, c]), worst_xyc=(int(x), int(y), int(c)),
        worst_actual=float(a[y, x, c]), worst_reference=float(r[y, x, c]),
        worst_sd=float(np.sqrt(max(var_total[y, x, c], min_var))),
        mean_ratio=_ratio(float(a.mean()), float(r.mean())), spp=spp,
        reference_spp=reference_spp, min_var=float(min_var), z_map=z.z_map, actual=a,
        reference=r,
    )


def assert_unbiased(
    actual: ImageLike,
    reference: ImageLike,
    reference_variance: np.ndarray | float | None = None,
    *,
    spp: int | None = None,
    reference_spp: int | None = None,
    actual_variance: np.ndarray | float | None = None,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    min_var: float | None = None,
    output_dir: str | os.PathLike | None = None,
) -> UnbiasedResult:
    """Assert that two Monte Carlo estimates of one image differ only by noise.

    Parameters
    ----------
    actual
        The image under test (array, ``pk.Image``, ``ExrImage`` or EXR path).
    reference
        The reference estimate, rendered with other seeds.
    reference_variance
        The variance of the reference's pixel means (HxWx3 or HxW, e.g.
        ``pk.Image.variance`` of the reference render); ``None`` reads the reference
        EXR's ``variance`` layer.
    spp
        The actual's samples per pixel (default: ``actual.spp`` / its EXR header).
    reference_spp
        The reference's total samples per pixel (default likewise).
    actual_variance
        The variance of the actual's pixel means, if known; default
        ``reference_variance * reference_spp / spp`` (same per-sample variance).
    alpha, pass_fraction
        Mitsuba's 0.01 and 0.9975.
    min_var
        Floor on ``var_a + var_r`` (default ``1e-4 / spp``, Mitsuba's floor on the
        per-sample variance).
    output_dir
        Where to write actual/reference/difference EXRs on failure.

    Returns
    -------
    UnbiasedResult
        On success.

    Raises
    ------
    ImagesDifferError
        An AssertionError, with the fraction of failing pixel-channels and the worst z.
    PhongkitError
        For bad input, as :func:`unbiased_test`.
    """
    __tracebackhide__ = True
    result = unbiased_test(actual, reference, reference_variance, spp=spp,
                           reference_spp=reference_spp, actual_variance=actual_variance,
                           alpha=alpha, pass_fraction=pass_fraction, min_var=min_var)
    if not result.passed:
        folder = _output_folder(output_dir)
        a, r = result.actual, result.reference
        attrs = {"alpha": float(alpha), "z_critical": result.z_critical}
        result.files.update({
            "actual": write_exr(folder / "actual.exr", a, attributes=attrs),
            "reference": write_exr(folder / "reference.exr", r, attributes=attrs),
            "difference": write_exr(folder / "difference.exr", a - r,
                                    aovs={"z": result.z_map,
                                          "over_fail": (result.z_map > result.z_critical)
                                          .astype(np.float32)}, attributes=attrs),
        })
        raise ImagesDifferError(result.message(), result, result.files)
    return result


def _metric_table() -> str:
    """The module docstring's list of metrics, as the registry has them (a test holds
    the docstring's copy to it; the docstring is static, it exists without ``-OO``)."""
    lines = []
    for m in metric_registry.METRICS.values():
        e = "v" if m.is_global else "e"
        rule = f"fails if {e} {'<' if m.higher_is_better else '>'} T = {m.fail:g}{m.unit}"
        lines += textwrap.wrap(f"- ``{m.name}`` ({m.kind}, {rule}): {e} = {m.formula}",
                               width=88, subsequent_indent="  ",
                               break_on_hyphens=False)
    return "\n".join(lines)
