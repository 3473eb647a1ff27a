"""Image metrics on linear-RGB float images (numpy only; no renderer needed).

Conventions (docs/design.md 3.4): every function takes the image under test ``x`` first and
the reference ``r`` second, both HxWx3 linear (Rec. 709 / sRGB primaries) arrays of the
same shape. Inputs are validated: a shape mismatch raises
:class:`~phongkit.errors.ImageMismatchError`, NaN or infinite values raise
:class:`~phongkit.errors.PhongkitError`. Scalars come back as Python floats, maps as
float32 arrays (HxWx3 per channel, or HxW per pixel).

Colour conversions and CIEDE2000 come from :mod:`phongkit.colorimetry`, HDR-FLIP from
:mod:`phongkit.flip` and the z-test's Student-t tails from :func:`tail_sf`: numpy only,
each held to colour-science, flip-evaluator and scipy.stats in the tests. Importing
those takes 0.3 to 1 s each; a comparison pays none of it.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from phongkit import colorimetry
from phongkit.errors import PhongkitError, check_same_shape
from phongkit.flip import FlipReference
from phongkit.metric_registry import (
    DEFAULT_FLIP_EXPOSURE,
    FORMULAS,
    METRICS,
    MIN_SAMPLE_VARIANCE,
    RELMSE_EPS,
    RSE_EPS,
    Metric,
    summary_metrics,
)

__all__ = [
    "DEFAULT_FLIP_EXPOSURE",
    "FORMULAS",
    "ImagePair",
    "METRICS",
    "Metric",
    "LUMINANCE_WEIGHTS",
    "MIN_SAMPLE_VARIANCE",
    "RELMSE_EPS",
    "RSE_EPS",
    "ZTestResult",
    "abs_error_map",
    "delta_e2000",
    "flip",
    "luminance",
    "mae",
    "mean_relative_standard_error",
    "noise_removed",
    "ratio_standard_error",
    "psnr_db",
    "relmse",
    "relmse_map",
    "rmse",
    "signed_error_map",
    "squared_error_map",
    "summary",
    "summary_metrics",
    "to_json",
    "undefined_to_null",
    "z_test",
]

#: Rec. 709 / sRGB luminance weights of linear R, G, B.
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])

# RELMSE_EPS, MIN_SAMPLE_VARIANCE, RSE_EPS, DEFAULT_FLIP_EXPOSURE, the Metric records and
# FORMULAS live in phongkit.metric_registry (numpy-free: the command line reads them).


# ------------------------------------------------------- undefined numbers, in words

def undefined_to_null(tree: object, reasons: Mapping[str, str] | None = None) -> object:
    """A copy of a metrics tree with every NaN or infinite float replaced by None.

    When the tree is a dict, its ``"undefined"`` entry maps each replaced value's dotted
    key to why it is undefined: the reason of the longest matching key prefix in
    ``reasons`` (e.g. ``{"decomposition": BLACK_GLOBAL_REASON}``), else "not a finite
    number".
    """
    reasons = dict(reasons or {})
    found: dict[str, str] = {}

    def why(key: str) -> str:
        matches = [p for p in reasons if key == p or key.startswith(p + ".")]
        return reasons[max(matches, key=len)] if matches else "not a finite number"

    def clean(value: object, key: str) -> object:
        if isinstance(value, Mapping):
            return {k: clean(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{key}.{i}") for i, v in enumerate(value)]
        if isinstance(value, float) and not math.isfinite(value):
            found[key] = why(key)
            return None
        return value

    result = clean(tree, "")
    if isinstance(result, dict) and found:
        result["undefined"] = {**result.get("undefined", {}), **found}
    return result


def to_json(tree: object, reasons: Mapping[str, str] | None = None) -> str:
    """Strict JSON of a metrics tree: no bare NaN (see :func:`undefined_to_null`)."""
    return json.dumps(undefined_to_null(tree, reasons), indent=2, allow_nan=False) + "\n"


# ------------------------------------------------------------------------ validation


def _as_finite(value: object, what: str) -> np.ndarray:
    """``value`` as a float64 array; PhongkitError if not real numbers or not finite."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise PhongkitError(f"{what} must hold real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    bad = ~np.isfinite(arr)
    if bad.any():
        n_nan, n_inf = int(np.isnan(arr).sum()), int(np.isinf(arr).sum())
        raise PhongkitError(
            f"{what} has {n_nan} NaN and {n_inf} infinite values; metrics need finite "
            "pixels (check the render for NaNs)"
        )
    return arr


def _as_image(value: object, what: str) -> np.ndarray:
    """``value`` as a finite float64 HxWx3 array."""
    arr = _as_finite(value, what)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.size == 0:
        raise PhongkitError(f"{what} must be a non-empty HxWx3 RGB image, got shape {arr.shape}")
    return arr


def _pair(x: object, r: object) -> tuple[np.ndarray, np.ndarray]:
    """Validate an (image, reference) pair: both finite HxWx3 of the same shape."""
    xa, ra = _as_image(x, "image"), _as_image(r, "reference")
    check_same_shape(xa, ra, names=("image", "reference"))
    return xa, ra


# ------------------------------------------------------------- per-pixel error maps


def luminance(img: np.ndarray) -> np.ndarray:
    """Rec. 709 relative luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` of an HxWx3
    linear image, as an HxW float64 array."""
    return _as_image(img, "image") @ LUMINANCE_WEIGHTS


def signed_error_map(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Signed error ``x - r`` per pixel and channel (HxWx3, float32)."""
    xa, ra = _pair(x, r)
    return (xa - ra).astype(np.float32)


def abs_error_map(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Absolute error ``|x - r|`` per pixel and channel (HxWx3, float32)."""
    xa, ra = _pair(x, r)
    return np.abs(xa - ra).astype(np.float32)


def squared_error_map(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Squared error ``(x - r)^2`` per pixel and channel (HxWx3, float32)."""
    xa, ra = _pair(x, r)
    return np.square(xa - ra).astype(np.float32)


def _check_eps(eps: float) -> None:
    if not (math.isfinite(eps) and eps > 0):
        raise PhongkitError(f"relMSE epsilon must be a positive number, got {eps}")


def _relmse_terms(xa: np.ndarray, ra: np.ndarray, eps: float) -> np.ndarray:
    _check_eps(eps)
    return np.square(xa - ra) / (np.square(ra) + eps)


def relmse_map(x: np.ndarray, r: np.ndarray, eps: float = RELMSE_EPS) -> np.ndarray:
    """Relative squared error ``(x - r)^2 / (r^2 + eps)`` per pixel and channel
    (HxWx3, float32); ``eps = 1e-2`` by default."""
    return _relmse_terms(*_pair(x, r), eps).astype(np.float32)


# ------------------------------------------------------------------- scalar metrics


def relmse(x: np.ndarray, r: np.ndarray, eps: float = RELMSE_EPS) -> float:
    """Relative mean squared error ``mean((x - r)^2 / (r^2 + eps))`` over all pixels and
    channels; ``eps = 1e-2`` by default (keeps dark reference pixels from dominating)."""
    return ImagePair(x, r).relmse(eps)


def mae(x: np.ndarray, r: np.ndarray) -> float:
    """Mean absolute error ``mean(|x - r|)`` over all pixels and channels."""
    return ImagePair(x, r).mae()


def rmse(x: np.ndarray, r: np.ndarray) -> float:
    """Root mean squared error ``sqrt(mean((x - r)^2))`` over all pixels and channels."""
    return ImagePair(x, r).rmse()


def psnr_db(x: np.ndarray, r: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of the displayed (sRGB-encoded) images.

    ``PSNR = 10 log10(1 / mean((s(x) - s(r))^2))`` with ``s(v) = sRGB_OETF(clip(v, 0, 1))``
    (the sRGB transfer function, :func:`phongkit.colorimetry.srgb_encode`) and peak 1; the
    mean runs over all pixels and channels. Identical displayed images give ``math.inf``.
    """
    return ImagePair(x, r).psnr_db()


def flip(
    x: np.ndarray, r: np.ndarray, *, exposure: tuple[float, float] | None = None,
    reference: FlipReference | None = None,
) -> tuple[float, np.ndarray]:
    """HDR-FLIP (Andersson et al. 2021) of ``x`` against the reference ``r``.

    What ``flip_evaluator.evaluate(r, x, "HDR")`` computes (:mod:`phongkit.flip`
    reproduces it: measured, to 3e-5 per pixel and 6e-6 in the mean): the ACES tone
    mapper, FLIP's default 67 pixels per degree, and exposures pinned to ``exposure =
    (start, stop)`` stops (default :data:`DEFAULT_FLIP_EXPOSURE` = (-3, 4)) so that
    scores compare across images. HDR-FLIP is defined for non-negative radiance:
    negative values are clipped to 0. Returns ``(mean, map)`` with the per-pixel error
    map HxW in [0, 1]; identical images give 0.

    ``reference``: ``r`` already preprocessed (a :class:`~phongkit.flip.FlipReference`
    of ``r`` at the same exposures, e.g. :attr:`ImagePair.flip_reference`), to score
    several images against one reference without preprocessing it each time.
    """
    xa, ra = _pair(x, r)
    start, stop = _exposure_range(DEFAULT_FLIP_EXPOSURE if exposure is None else exposure)
    if reference is None:
        reference = FlipReference(ra, (start, stop))
    elif reference.exposure != (start, stop):
        raise PhongkitError(f"the FLIP reference given was made at exposures "
                            f"{reference.exposure}, not at ({start}, {stop})")
    elif not reference.holds(ra):
        raise PhongkitError("the FLIP reference given was made of another image than the "
                            "reference r; preprocess r itself (FlipReference(r, exposure))")
    return reference.evaluate(xa)


def _exposure_range(exposure: object) -> tuple[float, float]:
    """Validate ``(start, stop)``: finite, start <= stop (flip-evaluator, given a reversed
    range, kills the process)."""
    try:
        start, stop = (float(v) for v in exposure)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise PhongkitError(
            f"FLIP exposure must be a (start, stop) pair of numbers, got {exposure!r}"
        ) from None
    if not (math.isfinite(start) and math.isfinite(stop) and start <= stop):
        raise PhongkitError(
            f"FLIP exposure range must be finite with start <= stop, got ({start}, {stop})"
        )
    return start, stop


def delta_e2000(
    x: np.ndarray, r: np.ndarray, *, scale: float | None = None
) -> tuple[float, float, np.ndarray]:
    """CIEDE2000 colour difference per pixel, with its mean and 95th percentile.

    Both images are multiplied by the same ``scale`` and converted linear sRGB -> XYZ ->
    CIE L*a*b* (D65 white, CIE 1931 2 degree observer), then
    ``dE = CIEDE2000(Lab(scale * x), Lab(scale * r))``. Default
    ``scale = 1 / P99(Y(r))``: the reference's 99th-percentile luminance becomes
    Lab's white (L* = 100), so light sources seen directly do not decide the scale. If
    that percentile is 0, the largest luminance of either image is used instead, and 1
    if both are black. Returns ``(mean, p95, map)`` with the HxW map; identical images
    give 0.
    """
    xa, ra = _pair(x, r)
    if scale is None:
        scale = _default_lab_scale(xa, ra)
    elif not (math.isfinite(scale) and scale > 0):
        raise PhongkitError(f"CIEDE2000 scale must be a positive number, got {scale}")
    de = colorimetry.delta_e2000(colorimetry.srgb_to_lab(xa * scale),
                                 colorimetry.srgb_to_lab(ra * scale))
    return float(de.mean()), float(np.percentile(de, 95)), de.astype(np.float32)


def _default_lab_scale(xa: np.ndarray, ra: np.ndarray) -> float:
    """``1 / P99(Y(r))``, else ``1 / max(Y(x), Y(r))``, else 1 (see :func:`delta_e2000`)."""
    y_ref, y_x = ra @ LUMINANCE_WEIGHTS, xa @ LUMINANCE_WEIGHTS
    for level in (np.percentile(y_ref, 99), max(y_ref.max(), y_x.max())):
        if level > 0:
            return 1.0 / float(level)
    return 1.0


# --------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class ZTestResult:
    """Outcome of :func:`z_test`.

    Attributes:
        passed: ``fraction_passed >= pass_fraction``.
        fraction_passed: fraction of pixel-channels whose p-value exceeds ``significance``.
        z_map: per pixel-channel z statistic (same shape as the images).
        p_min: the smallest two-sided p-value.
        significance: the Sidak-corrected per-test level ``1 - (1 - alpha)^(1/n)``.
        n: number of pixel-channels tested.
    """

    passed: bool
    fraction_passed: float
    z_map: np.ndarray = field(repr=False, compare=False)
    p_min: float
    significance: float
    n: int


def _variance(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A variance argument (None = exact, scalar, or array of ``shape``) as float64."""
    if value is None:
        return np.zeros(shape)
    var = _as_finite(value, what)
    if var.ndim != 0 and var.shape != shape:
        raise PhongkitError(f"{what} must be a scalar or have shape {shape}, got {var.shape}")
    if (var < 0).any():
        raise PhongkitError(f"{what} has negative values; it must be a variance")
    return np.broadcast_to(var, shape)


def z_test(
    a: np.ndarray,
    b: np.ndarray,
    var_a: np.ndarray | float | None,
    var_b: np.ndarray | float | None,
    *,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    min_var: float = 1e-8,
    dof: float | None = None,
) -> ZTestResult:
    """Per pixel-channel two-sided z-test that two independent unbiased estimates agree.

    ``var_a`` and ``var_b`` are the variances *of the estimates* (of the pixel means,
    i.e. per-sample variance / spp), per pixel-channel or scalar; ``None`` or 0 marks an
    exact image. With ``n`` pixel-channels::

        z = |a - b| / sqrt(max(var_a + var_b, min_var))
        p = 2 (1 - Phi(z))                         (tail_sf)
        significance = 1 - (1 - alpha)^(1/n)       (Sidak correction)
        passed = mean(p > significance) >= pass_fraction

    This is the acceptance rule of Mitsuba 3's own render tests (alpha 0.01, 99.75 %),
    with the variance of both sides instead of the reference's only. It assumes
    independent pixels (use a box reconstruction filter). ``min_var`` keeps pixels with
    zero estimated variance (e.g. black in both) from producing infinite z.

    ``dof``: when the variances are *estimated* from a few independent passes, the
    statistic follows Student's t, not a normal law, and its tails at Sidak-corrected
    levels are much heavier (P(|t_3| > 5) = 1.5 %); give the degrees of freedom
    (passes - 1; for two estimated sides the smaller of the two, a conservative Welch
    bound) and the p-values come from Student's t (:func:`tail_sf`).
    """
    aa, ba = _as_finite(a, "first estimate"), _as_finite(b, "second estimate")
    check_same_shape(aa, ba, names=("first estimate", "second estimate"))
    if aa.size == 0:
        raise PhongkitError("z-test needs at least one pixel")
    if not 0 < alpha < 1 or not 0 < pass_fraction <= 1 or not min_var > 0:
        raise PhongkitError(
            "z-test needs 0 < alpha < 1, 0 < pass_fraction <= 1 and min_var > 0, got "
            f"alpha={alpha}, pass_fraction={pass_fraction}, min_var={min_var}"
        )
    var = _variance(var_a, aa.shape, "var_a") + _variance(var_b, aa.shape, "var_b")
    z = np.abs(aa - ba) / np.sqrt(np.maximum(var, min_var))
    if dof is not None and not dof > 0:
        raise PhongkitError(f"z-test degrees of freedom must be > 0, got {dof}")
    n = int(aa.size)
    significance = float(-np.expm1(np.log1p(-alpha) / n))  # 1 - (1 - alpha)^(1/n), exactly
    # p = 2 sf(z) > significance  <=>  z < isf(significance / 2): two tail evaluations in
    # all, not one per pixel (and no scipy import, 0.3 s).
    fraction = float((z < tail_isf(significance / 2, dof)).mean())
    return ZTestResult(
        passed=fraction >= pass_fraction,
        fraction_passed=fraction,
        z_map=z,
        p_min=2.0 * tail_sf(float(z.max()), dof),
        significance=significance,
        n=n,
    )


def tail_sf(x: float, dof: float | None = None) -> float:
    """P(T > x): the upper tail of Student's t with ``dof`` degrees of freedom, or of the
    standard normal law with ``dof=None``.

    Student: P(T > x) = I_{dof / (dof + x^2)}(dof / 2, 1 / 2) / 2 for x >= 0, with the
    regularized incomplete beta function I (:func:`_incomplete_beta`); symmetric below 0.
    Normal: erfc(x / sqrt 2) / 2. Agrees with scipy.stats to 1e-10, relative (tests).
    """
    if dof is None:
        return 0.5 * math.erfc(x / math.sqrt(2.0))
    if math.isinf(x):
        return 0.0 if x > 0 else 1.0
    # x and 1 - x of the beta function both written out: no cancellation near x = 0.
    tail = 0.5 * _incomplete_beta(dof / 2.0, 0.5, dof / (dof + x * x), x * x / (dof + x * x))
    return tail if x >= 0 else 1.0 - tail


def tail_isf(q: float, dof: float | None = None) -> float:
    """The x with P(T > x) = q, 0 < q <= 1/2 (the inverse of :func:`tail_sf`), by
    bisection to the last bit."""
    if not 0.0 < q <= 0.5:
        raise PhongkitError(f"tail probability must be in (0, 0.5], got {q}")
    if q == 0.5:
        return 0.0
    lo, hi = 0.0, 1.0
    while tail_sf(hi, dof) > q:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if tail_sf(mid, dof) > q else (lo, mid)
    return hi


def _incomplete_beta(a: float, b: float, x: float, y: float) -> float:
    """The regularized incomplete beta function I_x(a, b), 0 <= x <= 1, y = 1 - x: the
    continued fraction (modified Lentz), on the side of x where it converges fast."""
    if x <= 0.0 or y <= 0.0:
        return 0.0 if x <= 0.0 else 1.0
    if x > (a + 1.0) / (a + b + 2.0):
        return 1.0 - _incomplete_beta(b, a, y, x)
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                 + a * math.log(x) + b * math.log(y))
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    fraction = d
    for m in range(1, 1000):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            fraction *= c * d
        if abs(c * d - 1.0) < 1e-16:
            break
    return math.exp(log_front) * fraction / a


def mean_relative_standard_error(
    mean: np.ndarray, var_of_mean: np.ndarray, eps: float = RSE_EPS
) -> float:
    """Noise level of an estimate: ``mean_pixels(sd(Y) / max(|Y|, eps))``.

    ``Y`` is the luminance of ``mean`` (HxWx3). ``var_of_mean`` is the variance of the
    estimate: HxW is taken as the variance of ``Y`` itself; HxWx3 per-channel variances
    give ``sd(Y) = sum_c w_c sqrt(var_c)`` (``w`` = Rec. 709 weights), exact for fully
    correlated channels, as path-traced channels nearly are, and otherwise an upper
    bound. ``eps = 1e-3`` keeps black pixels finite. 0.01 means "1 % noise".
    """
    y = luminance(mean)
    var = _as_finite(var_of_mean, "variance")
    if (var < 0).any():
        raise PhongkitError("variance has negative values")
    if var.shape == y.shape:
        sd_y = np.sqrt(var)
    elif var.shape == y.shape + (3,):
        sd_y = np.sqrt(var) @ LUMINANCE_WEIGHTS
    else:
        raise PhongkitError(
            f"variance must have shape {y.shape} or {y.shape + (3,)}, got {var.shape}"
        )
    if not (math.isfinite(eps) and eps > 0):
        raise PhongkitError(f"relative-error epsilon must be a positive number, got {eps}")
    return float((sd_y / np.maximum(np.abs(y), eps)).mean())


# ------------------------------------------------------------------ uncertainty


def ratio_standard_error(part: np.ndarray, total: np.ndarray, var_part: np.ndarray,
                         var_total: np.ndarray, cov: np.ndarray) -> float | None:
    """Standard error of ``f = sum Y(part) / sum Y(total)`` (sums over pixels), by the
    delta method with independent pixels (FORMULAS["fraction_se"]).

    Every argument is HxWx3 per pixel and channel: the pixel means, the variances of the
    two means and their covariance. Per channel ``Var(part - f total) = var_part -
    2 f cov + f^2 var_total``; luminance takes the channels as fully correlated
    (``sd(Y) = sum_c w_c sd_c``), an upper bound that is exact for grey light. ``None``
    where ``sum Y(total)`` is not positive (the fraction is undefined).
    """
    part, total, var_part, var_total, cov = (np.asarray(a, dtype=np.float64) for a in
                                             (part, total, var_part, var_total, cov))
    sum_total = float((total @ LUMINANCE_WEIGHTS).sum())
    if not sum_total > 0:
        return None
    f = float((part @ LUMINANCE_WEIGHTS).sum()) / sum_total
    var_u = np.maximum(var_part - 2 * f * cov + f * f * var_total, 0.0)
    sd_y = np.sqrt(var_u) @ LUMINANCE_WEIGHTS
    return float(np.sqrt(np.square(sd_y).sum()) / sum_total)


def noise_removed(x: np.ndarray, r: np.ndarray, var_x: np.ndarray, var_r: np.ndarray,
                  eps: float = RELMSE_EPS) -> dict[str, float]:
    """relMSE and RMSE of ``x`` against ``r`` with the part due to the renders' noise
    removed, and MAE's noise floor (FORMULAS). ``var_x``, ``var_r``: the variances of the
    pixel means (HxWx3) of two independent, unbiased renders; per pixel
    ``E[(x - r)^2] = (x - y)^2 + Var x + Var r`` for the true ``y``: exact for RMSE;
    relMSE's denominator keeps the reference's noise (to first order)."""
    xa, ra = _pair(x, r)
    var_x, var_r = (_variance(v, xa.shape, what) for v, what in
                    ((var_x, "variance of the image"), (var_r, "variance of the reference")))
    noise = var_x + var_r
    squared = np.square(xa - ra) - noise
    return {
        "relmse_noise_removed": max(float((squared / (np.square(ra) + eps)).mean()), 0.0),
        "rmse_noise_removed": math.sqrt(max(float(squared.mean()), 0.0)),
        "mae_noise_floor": float((math.sqrt(2 / math.pi) * np.sqrt(noise)).mean()),
    }


# ------------------------------------------------------------------------ summary


class ImagePair:
    """An image ``x`` and its reference ``r`` (validated once), with every metric of
    :mod:`phongkit.metric_registry` computed on demand and the costly ones (HDR-FLIP,
    CIEDE2000) at most once: the error maps a page shows and the numbers it states come
    from the same evaluation. :attr:`flip_reference` is ``r`` preprocessed for HDR-FLIP,
    for scoring other images against the same reference (the ladder).

    The cheap metrics run over bands of rows, so their temporaries are a few MB however
    large the images (a 4096x4096 pair holds 800 MB as float64 already).
    """

    #: pixels per band of rows.
    BAND_PIXELS = 1 << 18

    def __init__(self, x: np.ndarray, r: np.ndarray) -> None:
        self.x, self.r = _pair(x, r)

    # ---------------------------------------------------------------- by bands of rows

    def _bands(self) -> Iterator[slice]:
        height, width = self.x.shape[:2]
        step = max(1, self.BAND_PIXELS // width)
        return (slice(y, y + step) for y in range(0, height, step))

    def _per_pixel(self, f: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
        """HxW float64 of ``f(x_band, r_band)`` (each HxWx3 -> HxW)."""
        out = np.empty(self.x.shape[:2])
        for rows in self._bands():
            out[rows] = f(self.x[rows], self.r[rows])
        return out

    def _mean(self, f: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> float:
        """Mean over all pixels and channels of ``f(x_band, r_band)``."""
        total = math.fsum(float(f(self.x[rows], self.r[rows]).sum()) for rows in self._bands())
        return total / self.x.size

    # ------------------------------------------------------------- per-pixel error maps

    @functools.cached_property
    def _max_abs(self) -> np.ndarray:
        return self._per_pixel(lambda x, r: np.abs(x - r).max(axis=2))

    def max_abs_map(self) -> np.ndarray:
        """``max_c |x - r|`` per pixel (HxW float64)."""
        return self._max_abs

    def max_rel_map(self, eps: float = RELMSE_EPS) -> np.ndarray:
        """``max_c |x - r| / (|r| + eps)`` per pixel (HxW float64)."""
        return self._per_pixel(lambda x, r: (np.abs(x - r) / (np.abs(r) + eps)).max(axis=2))

    def mean_relmse_map(self, eps: float = RELMSE_EPS) -> np.ndarray:
        """``mean_c (x - r)^2 / (r^2 + eps)`` per pixel (HxW float64)."""
        return self._per_pixel(lambda x, r: _relmse_terms(x, r, eps).mean(axis=2))

    # ------------------------------------------------------------------ global numbers

    def relmse(self, eps: float = RELMSE_EPS) -> float:
        """:func:`relmse`."""
        _check_eps(eps)
        return self._mean(lambda x, r: _relmse_terms(x, r, eps))

    def mae(self) -> float:
        """:func:`mae`."""
        return self._mean(lambda x, r: np.abs(x - r))

    def rmse(self) -> float:
        """:func:`rmse`."""
        return math.sqrt(self._mean(lambda x, r: np.square(x - r)))

    def psnr_db(self) -> float:
        """:func:`psnr_db`."""
        def displayed(v: np.ndarray) -> np.ndarray:
            return colorimetry.srgb_encode(np.clip(v, 0.0, 1.0))

        mse = self._mean(lambda x, r: np.square(displayed(x) - displayed(r)))
        return math.inf if mse == 0.0 else float(-10.0 * math.log10(mse))

    @functools.cached_property
    def flip_reference(self) -> FlipReference:
        """``r`` preprocessed for :func:`flip` at :data:`DEFAULT_FLIP_EXPOSURE`."""
        return FlipReference.of(self.r, DEFAULT_FLIP_EXPOSURE)

    @functools.cached_property
    def flip(self) -> tuple[float, np.ndarray]:
        """``(mean, HxW map)`` of :func:`flip`."""
        return flip(self.x, self.r, reference=self.flip_reference)

    @functools.cached_property
    def delta_e2000(self) -> tuple[float, float, np.ndarray]:
        """``(mean, p95, HxW map)`` of :func:`delta_e2000`."""
        return delta_e2000(self.x, self.r)

    def summary(self) -> dict[str, float | None]:
        """Every metric of :func:`~phongkit.metric_registry.summary_metrics` under its
        ``summary_key`` (see :func:`summary`); an infinite value is None."""
        values = {m.summary_key: m.value(self) for m in summary_metrics()}
        return {key: None if math.isinf(v) else float(v) for key, v in values.items()}


def summary(x: np.ndarray, r: np.ndarray) -> dict[str, float | None]:
    """All scalar metrics of ``x`` against ``r`` with their defaults, JSON-ready.

    Keys (the ``summary_key`` of :func:`~phongkit.metric_registry.summary_metrics`):
    ``relmse``, ``mae``, ``rmse``, ``psnr_db`` (``None``
    when the displayed images are identical, i.e. infinite PSNR, which JSON cannot hold),
    ``flip`` (HDR-FLIP mean), ``delta_e2000_mean`` and ``delta_e2000_p95`` (scale 1 / P99
    of the reference's luminance).
    """
    return ImagePair(x, r).summary()
