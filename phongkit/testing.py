"""Image assertions for tests: EXR comparisons with stated tolerances, and a z-test.

Two ways to compare an image under test (``actual``) with a ``reference``; both take
numpy arrays (HxWx3, or HxW gray), ``pk.Image`` / :class:`~phongkit.exr.ExrImage`
objects (anything with an ``.rgb`` array) or paths of EXR files (R, G, B are compared;
AOV layers are ignored)::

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

{metric_table}

(``psnr`` is the one where higher is better: it fails *below* its threshold.) The
formulas are :data:`phongkit.metrics.SUMMARY_METRICS` and
:data:`~phongkit.metrics.PER_PIXEL_FORMULAS` (the epsilon is
:data:`phongkit.metrics.RELMSE_EPS`); ``mean_relmse``, ``mae``,
``rmse``, ``psnr``, ``flip`` and ``delta_e`` are the functions of
:mod:`phongkit.metrics` (DESIGN.md 3.4). A NaN or infinite pixel in either image is a
failing pixel with infinite error (a global metric then fails outright).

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
(DESIGN.md 2) accept an image when, per pixel-channel, ``z = |a - r| / sqrt(var_a +
var_r)`` is small: two-sided p-values against the Sidak-corrected level ``1 - (1 -
alpha)^(1/n)`` (n pixel-channels, alpha 0.01), and at least 99.75 % of the
pixel-channels pass (:func:`phongkit.metrics.z_test`). ``var_r`` is the variance of the
reference's pixel means (e.g. from :func:`phongkit.render.render_passes`); ``var_a``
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
estimated from 32 passes (as :func:`~phongkit.render.render_passes` makes it) Mitsuba's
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
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import numpy as np

from phongkit import metrics
from phongkit.errors import ImageMismatchError, PhongkitError
from phongkit.exr import check_same_shape, read_exr, write_exr

__all__ = [
    "GLOBAL_METRICS",
    "METRICS",
    "PER_PIXEL_METRICS",
    "ImageComparison",
    "ImageWarning",
    "ImagesDifferError",
    "UnbiasedResult",
    "assert_images_close",
    "assert_unbiased",
    "compare_images",
    "load_image",
    "resolve_metric",
    "unbiased_test",
]

ImageLike = Union[np.ndarray, str, os.PathLike, object]

#: The formulas live in :mod:`phongkit.metrics` (one table for metrics.json, the report,
#: ``phongkit diff`` and these); here: each metric's default thresholds.
_FORMULA = {m.name: m.formula for m in metrics.SUMMARY_METRICS}

#: per-pixel metric -> (description, default fail threshold).
PER_PIXEL_METRICS: dict[str, tuple[str, float]] = {
    name: (formula, 1e-6) for name, formula in metrics.PER_PIXEL_FORMULAS.items()
}

#: global metric -> (description, default fail threshold, True if higher is better).
GLOBAL_METRICS: dict[str, tuple[str, float, bool]] = {
    "mean_relmse": (_FORMULA["relmse"], 1e-4, False),
    "mae": (_FORMULA["mae"], 1e-3, False),
    "rmse": (_FORMULA["rmse"], 1e-3, False),
    "psnr": (_FORMULA["psnr_db"], 40.0, True),
    "flip": (_FORMULA["flip"], 0.01, False),
    "delta_e": (_FORMULA["delta_e2000_mean"], 1.0, False),
}

#: every metric name :func:`compare_images` accepts.
METRICS = (*PER_PIXEL_METRICS, *GLOBAL_METRICS)

_ALIASES = {"relmse_map": "relmse", "relative": "rel", "absolute": "abs",
            "psnr_db": "psnr", "delta_e2000": "delta_e", "ciede2000": "delta_e"}

#: Mitsuba's floor on the per-sample variance in its render tests.
MITSUBA_MIN_SAMPLE_VARIANCE = 1e-4


class ImagesDifferError(AssertionError):
    """An image assertion failed; ``.result`` holds the comparison and ``.files`` the
    EXRs written for inspection (name -> path)."""

    def __init__(self, message: str, result: object, files: Mapping[str, Path]) -> None:
        super().__init__(message)
        self.result = result
        self.files = dict(files)


class ImageWarning(UserWarning):
    """An image comparison crossed its warning threshold but not its failure one."""


# ---------------------------------------------------------------------------- inputs


def load_image(value: ImageLike,
               what: str = "image") -> tuple[np.ndarray, dict[str, object], dict]:
    """(rgb float64 HxWx3, metadata, aovs) of an array, an image object or an EXR path.

    An HxW gray array becomes HxWx3; ``what`` names the image in error messages."""
    meta: dict[str, object] = {}
    aovs: dict = {}
    if isinstance(value, (str, os.PathLike)):
        exr = read_exr(value)
        rgb, meta, aovs = exr.rgb, dict(exr.attributes), dict(exr.aovs)
        meta["path"] = str(exr.path)
    elif hasattr(value, "rgb"):
        rgb = value.rgb
        if hasattr(value, "metadata"):  # pk.Image
            meta = dict(value.metadata)
        elif hasattr(value, "attributes"):  # ExrImage
            meta = dict(value.attributes)
            if getattr(value, "path", None) is not None:
                meta["path"] = str(value.path)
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
    return arr.astype(np.float64), meta, aovs


def _describe(value: ImageLike, meta: Mapping[str, object]) -> str:
    if "path" in meta:
        return str(meta["path"])
    return type(value).__name__


def resolve_metric(metric: str) -> str:
    """A metric name or alias (``psnr_db``, ``ciede2000``, ...) -> its name in METRICS."""
    name = _ALIASES.get(str(metric).lower(), str(metric).lower())
    if name not in METRICS:
        raise PhongkitError(f"unknown metric {metric!r}; use one of {', '.join(METRICS)}")
    return name


def _check_threshold(value: float | None, name: str, *, allow_none: bool = True) -> None:
    if value is None:
        if not allow_none:
            raise PhongkitError(f"{name} must be a number")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise PhongkitError(f"{name} must be a number, got {value!r}")
    if math.isnan(value) or value < 0:
        raise PhongkitError(f"{name} must be >= 0, got {value}")


# ------------------------------------------------------------------ per-pixel errors


def _error_map(metric: str, pair: metrics.ImagePair, bad: np.ndarray) -> np.ndarray:
    """Per-pixel HxW error of ``metric`` (the map a global metric is summarised from);
    ``pair`` holds the images with their non-finite pixels (``bad``) set to 0."""
    a0, r0 = pair.x, pair.r
    diff = np.abs(a0 - r0)
    if metric == "abs" or metric in ("mae", "rmse", "psnr"):
        err = diff.max(axis=2)
    elif metric == "rel":
        err = (diff / (np.abs(r0) + metrics.RELMSE_EPS)).max(axis=2)
    elif metric in ("relmse", "mean_relmse"):
        err = (np.square(diff) / (np.square(r0) + metrics.RELMSE_EPS)).mean(axis=2)
    elif metric == "flip":
        err = pair.flip[1].astype(np.float64)
    elif metric == "delta_e":
        err = pair.delta_e2000[2].astype(np.float64)
    else:  # pragma: no cover - guarded by resolve_metric
        raise AssertionError(metric)
    return np.where(bad, np.inf, err)


def _global_value(metric: str, pair: metrics.ImagePair) -> float:
    if metric == "mean_relmse":
        return metrics.relmse(pair.x, pair.r)
    if metric == "mae":
        return metrics.mae(pair.x, pair.r)
    if metric == "rmse":
        return metrics.rmse(pair.x, pair.r)
    if metric == "psnr":
        return metrics.psnr_db(pair.x, pair.r)
    if metric == "flip":
        return pair.flip[0]
    if metric == "delta_e":
        return pair.delta_e2000[0]
    raise AssertionError(metric)  # pragma: no cover


# ------------------------------------------------------------------------- comparison


@dataclass
class ImageComparison:
    """The outcome of :func:`compare_images` (nothing raised, nothing written yet).

    ``verdict`` is ``"ok"``, ``"warning"`` or ``"failure"`` and ``reasons`` says why (one
    sentence per crossed threshold). For a per-pixel metric ``value`` is the largest
    pixel error; for a global one the metric's value.
    """

    metric: str
    kind: str  # "per-pixel" | "global"
    value: float
    fail: float
    failpercent: float
    hardfail: float | None
    warn: float | None
    warnpercent: float
    hardwarn: float | None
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
    #: the images (non-finite pixels set to 0) with FLIP and CIEDE2000 computed at most
    #: once: ``pair.summary()`` reuses what the metric already computed.
    pair: metrics.ImagePair | None = field(default=None, repr=False, compare=False)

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
        if self.actual is not None and self.n_nonfinite == 0:
            lines.append(f"  mean relMSE {metrics.relmse(self.actual, self.reference):.4g}, "
                         f"max |a - r| {np.abs(self.actual - self.reference).max():.4g}, "
                         f"mean actual / mean reference "
                         f"{_ratio(self.actual.mean(), self.reference.mean()):.4g}")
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
    *,
    metric: str = "relmse",
    fail: float | None = None,
    failpercent: float = 0.0,
    hardfail: float | None = None,
    warn: float | None = None,
    warnpercent: float = 0.0,
    hardwarn: float | None = None,
) -> ImageComparison:
    """Compare ``actual`` with ``reference`` under ``metric`` (module docstring's table).

    Returns an :class:`ImageComparison` with the verdict; raises only for bad input
    (:class:`~phongkit.errors.ExrFileError` for an unreadable file,
    :class:`~phongkit.errors.ImageMismatchError` for different sizes,
    :class:`~phongkit.errors.PhongkitError` for bad arguments). ``fail=None`` takes the
    metric's default; ``warn=None`` and ``hardfail=None`` / ``hardwarn=None`` switch
    those checks off.
    """
    name = resolve_metric(metric)
    a, meta_a, _ = load_image(actual, "actual image")
    r, meta_r, _ = load_image(reference, "reference image")
    check_same_shape(a, r, names=(f"actual ({_describe(actual, meta_a)})",
                                  f"reference ({_describe(reference, meta_r)})"))
    if fail is None:
        fail = GLOBAL_METRICS[name][1] if name in GLOBAL_METRICS else PER_PIXEL_METRICS[name][1]
    _check_tolerances(name, fail=fail, failpercent=failpercent, hardfail=hardfail, warn=warn,
                      warnpercent=warnpercent, hardwarn=hardwarn)
    result = _measure(name, a, r, fail=fail, failpercent=failpercent, hardfail=hardfail,
                      warn=warn, warnpercent=warnpercent, hardwarn=hardwarn)
    if result.kind == "global":
        _judge_global(result)
    else:
        _judge_per_pixel(result)
    return result


def _check_tolerances(name: str, **tolerances: float | None) -> None:
    for label, value in tolerances.items():
        _check_threshold(value, label, allow_none=label != "fail")
    failpercent, warnpercent = tolerances["failpercent"], tolerances["warnpercent"]
    if not 0 <= failpercent <= 100 or not 0 <= warnpercent <= 100:
        raise PhongkitError("failpercent and warnpercent are percentages in [0, 100], got "
                            f"{failpercent} and {warnpercent}")
    if name in GLOBAL_METRICS and (failpercent or warnpercent
                                   or tolerances["hardfail"] is not None
                                   or tolerances["hardwarn"] is not None):
        raise PhongkitError(f"{name} is a global metric (one number per image): failpercent, "
                            "warnpercent, hardfail and hardwarn apply to the per-pixel metrics "
                            f"{', '.join(PER_PIXEL_METRICS)}")


def _measure(name: str, a: np.ndarray, r: np.ndarray, *, fail: float, failpercent: float,
             hardfail: float | None, warn: float | None, warnpercent: float,
             hardwarn: float | None) -> ImageComparison:
    """The error map, its worst pixel and the counts over the thresholds (no verdict)."""
    bad = ~(np.isfinite(a).all(axis=2) & np.isfinite(r).all(axis=2))
    pair = metrics.ImagePair(np.where(bad[..., None], 0.0, a), np.where(bad[..., None], 0.0, r))
    err = _error_map(name, pair, bad)
    y, x = np.unravel_index(int(np.argmax(err)), err.shape)
    is_global = name in GLOBAL_METRICS
    result = ImageComparison(
        metric=name, kind="global" if is_global else "per-pixel", value=float(err.max()),
        fail=float(fail), failpercent=float(failpercent), hardfail=hardfail, warn=warn,
        warnpercent=float(warnpercent), hardwarn=hardwarn, n_pixels=int(err.size),
        n_over_fail=int((err > fail).sum()),
        n_over_warn=int((err > warn).sum()) if warn is not None else 0,
        n_nonfinite=int(bad.sum()), worst_xy=(int(x), int(y)), worst_error=float(err[y, x]),
        worst_actual=tuple(float(v) for v in a[y, x]),
        worst_reference=tuple(float(v) for v in r[y, x]),
        error_map=err.astype(np.float32), actual=a, reference=r, pair=pair,
    )
    if is_global:
        result.value = math.nan if bad.any() else _global_value(name, pair)
    return result


def _judge_global(result: ImageComparison) -> None:
    """A global metric's verdict: its one value against fail and warn."""
    name, value, fail, warn = result.metric, result.value, result.fail, result.warn
    higher = GLOBAL_METRICS[name][2]
    unit = " dB" if higher else ""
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
    name, maxerr, n_pixels = result.metric, result.value, result.n_pixels
    fail, failpercent, hardfail = result.fail, result.failpercent, result.hardfail
    warn, warnpercent, hardwarn = result.warn, result.warnpercent, result.hardwarn
    n_over_fail, n_over_warn = result.n_over_fail, result.n_over_warn
    pct = result.percent_over_fail
    if n_over_fail and pct > failpercent:
        result.verdict = "failure"
        result.reasons.append(
            f"{n_over_fail} of {n_pixels} pixels ({pct:.3g} %) have {name} error > fail "
            f"{fail:.4g}, more than failpercent {failpercent:.3g} %; the largest is "
            f"{maxerr:.4g} ({_over(maxerr, fail)})")
    if hardfail is not None and maxerr > hardfail:
        result.verdict = "failure"
        result.reasons.append(f"a pixel has {name} error {maxerr:.4g} > hardfail "
                              f"{hardfail:.4g} ({_over(maxerr, hardfail)})")
    if result.verdict != "failure":
        if warn is not None and n_over_warn and result.percent_over_warn > warnpercent:
            result.verdict = "warning"
            result.reasons.append(
                f"{n_over_warn} of {n_pixels} pixels ({result.percent_over_warn:.3g} %) have "
                f"{name} error > warn {warn:.4g}, more than warnpercent {warnpercent:.3g} %")
        if hardwarn is not None and maxerr > hardwarn:
            result.verdict = "warning"
            result.reasons.append(f"a pixel has {name} error {maxerr:.4g} > hardwarn "
                                  f"{hardwarn:.4g}")
    if result.verdict == "ok":
        result.reasons.append(f"{n_over_fail} of {n_pixels} pixels ({pct:.3g} %) over fail "
                              f"{fail:.4g} (failpercent {failpercent:.3g} %); largest error "
                              f"{maxerr:.4g}")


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

    Returns name -> path and records them in ``result.files``. ``output_dir=None`` makes
    a ``phongkit-diff-*`` folder in the temporary directory.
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
    *,
    metric: str = "relmse",
    fail: float | None = None,
    failpercent: float = 0.0,
    hardfail: float | None = None,
    warn: float | None = None,
    warnpercent: float = 0.0,
    hardwarn: float | None = None,
    output_dir: str | os.PathLike | None = None,
) -> ImageComparison:
    """Assert that ``actual`` matches ``reference`` within tolerances (idiff semantics).

    See the module docstring for the metrics, their defaults and the rule. Passes
    silently, issues an :class:`ImageWarning` on a warning, and on failure writes the
    actual, reference and difference EXRs (into ``output_dir``, else a temporary
    folder) and raises :class:`ImagesDifferError` whose message says which metric, by
    how much, where the worst pixel is and where the files are. Returns the
    :class:`ImageComparison` when it passes.
    """
    __tracebackhide__ = True
    result = compare_images(actual, reference, metric=metric, fail=fail,
                            failpercent=failpercent, hardfail=hardfail, warn=warn,
                            warnpercent=warnpercent, hardwarn=hardwarn)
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
    for a failed test (see :func:`assert_unbiased` for the arguments)."""
    a, meta_a, _ = load_image(actual, "actual image")
    r, meta_r, aovs_r = load_image(reference, "reference image")
    check_same_shape(a, r, names=(f"actual ({_describe(actual, meta_a)})",
                                  f"reference ({_describe(reference, meta_r)})"))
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
        min_var = MITSUBA_MIN_SAMPLE_VARIANCE / spp if spp else 1e-8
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

    Args:
        actual: the image under test (array, ``pk.Image``, ``ExrImage`` or EXR path).
        reference: the reference estimate, rendered with other seeds.
        reference_variance: the variance of the reference's pixel means (HxWx3 or HxW,
            e.g. the second result of :func:`phongkit.render.render_passes`); ``None``
            reads the reference EXR's ``variance`` layer.
        spp: the actual's samples per pixel (default: ``actual.spp`` / its EXR header).
        reference_spp: the reference's total samples per pixel (default likewise).
        actual_variance: the variance of the actual's pixel means, if known; default
            ``reference_variance * reference_spp / spp`` (same per-sample variance).
        alpha, pass_fraction: Mitsuba's 0.01 and 0.9975.
        min_var: floor on ``var_a + var_r`` (default ``1e-4 / spp``, Mitsuba's floor on
            the per-sample variance).
        output_dir: where to write actual/reference/difference EXRs on failure.

    Raises :class:`ImagesDifferError` (an AssertionError) with the fraction of failing
    pixel-channels and the worst z; returns the :class:`UnbiasedResult` on success.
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
    """The module docstring's table of metrics, from the tables above."""
    rows = [(f"``{name}``", "per-pixel", f"``e = {formula}``", "e > T", f"{default:g}")
            for name, (formula, default) in PER_PIXEL_METRICS.items()]
    rows += [(f"``{name}``", "global", f"v = {formula}", "v < T" if higher else "v > T",
              f"{default:g}{' dB' if higher else ''}")
             for name, (formula, default, higher) in GLOBAL_METRICS.items()]
    head = ("metric", "kind", "e (per pixel) or v (global); x actual, r reference", "fails",
            "default T")
    widths = [max(len(row[i]) for row in (head, *rows)) for i in range(len(head))]
    rule = "  ".join("=" * w for w in widths)
    lines = [rule, "  ".join(h.ljust(w) for h, w in zip(head, widths)).rstrip(), rule]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    return "\n".join([*lines, rule])


__doc__ = __doc__.replace("{metric_table}", _metric_table())
