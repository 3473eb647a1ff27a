"""Image metrics on linear-RGB float images (numpy only; no renderer needed).

Conventions (DESIGN.md 3.4): every function takes the image under test ``x`` first and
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
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from phongkit import colorimetry
from phongkit.errors import PhongkitError
from phongkit.exr import check_same_shape
from phongkit.flip import FlipReference

__all__ = [
    "DEFAULT_FLIP_EXPOSURE",
    "FORMULAS",
    "ImagePair",
    "Metric",
    "PER_PIXEL_FORMULAS",
    "SUMMARY_METRICS",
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
    "to_json",
    "undefined_to_null",
    "z_test",
]

#: Rec. 709 / sRGB luminance weights of linear R, G, B.
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])

#: epsilon of relMSE, in squared radiance units (DESIGN.md 3.4).
RELMSE_EPS = 1e-2

#: Mitsuba's floor on the per-sample variance in its render tests (var of a mean of n
#: samples: MIN_SAMPLE_VARIANCE / n), so pixels whose samples happen to agree do not fail.
MIN_SAMPLE_VARIANCE = 1e-4

#: floor on |mean luminance| in the relative standard error.
RSE_EPS = 1e-3

#: Pinned HDR-FLIP exposure range (start, stop) in stops. FLIP's own choice depends on the
#: reference (measured with flip-evaluator 1.7: start = 1.08 - log2(max Y), stop = 1.08 -
#: log2(median Y)), which makes scores incomparable across images. (-3, 4) is what FLIP
#: would pick for a reference with peak luminance ~17 (covers the Cornell-box light, Y ~ 14,
#: seen directly) and median luminance ~0.13 (a dim diffuse interior);
#: ceil(4 - (-3)) = 7 exposures are evaluated.
DEFAULT_FLIP_EXPOSURE = (-3.0, 4.0)


# ------------------------------------------------------------------ the metric table


@dataclass(frozen=True)
class Metric:
    """One number of :func:`summary`: its key (``local_vs_global.<name>`` in metrics.json),
    the label pages and ``phongkit diff`` show, its formula, and how pages format it."""

    name: str
    label: str
    formula: str
    fmt: str = "sig4"


#: THE table of the image metrics: metrics.json's formulas, the report's rows, ``phongkit
#: diff``'s lines and the tables of :mod:`phongkit.testing` all come from here.
SUMMARY_METRICS = (
    Metric("relmse", "relMSE", f"mean((x - r)^2 / (r^2 + eps)), eps = {RELMSE_EPS:g}"),
    Metric("mae", "MAE", "mean(|x - r|)"),
    Metric("rmse", "RMSE", "sqrt(mean((x - r)^2))"),
    Metric("psnr_db", "PSNR (dB)", "10 log10(1 / mean((srgb(x) - srgb(r))^2)), images "
           "clamped to [0, 1]", fmt="db"),
    Metric("flip", "HDR-FLIP mean", "HDR-FLIP mean, exposures pinned to "
           f"[{DEFAULT_FLIP_EXPOSURE[0]:g}, {DEFAULT_FLIP_EXPOSURE[1]:g}] stops"),
    Metric("delta_e2000_mean", "CIEDE2000 mean", "CIEDE2000 of linear sRGB -> XYZ -> Lab "
           "(D65), both scaled by 1/P99(Y_ref)"),
    Metric("delta_e2000_p95", "CIEDE2000 95th pct",
           "95th percentile of the same per-pixel CIEDE2000"),
)

#: Per-pixel error maps of :mod:`phongkit.testing` (``c`` runs over R, G, B).
PER_PIXEL_FORMULAS = {
    "abs": "max_c |x - r|",
    "rel": f"max_c |x - r| / (|r| + {RELMSE_EPS:g})",
    "relmse": f"mean_c (x - r)^2 / (r^2 + {RELMSE_EPS:g})",
}

#: metrics.json's ``formulas``: every number a comparison reports, with its definition.
FORMULAS = {
    **{m.name: m.formula for m in SUMMARY_METRICS},
    "delta_e2000": SUMMARY_METRICS[5].formula,  # the key metrics.json files have used
    "z_test": f"|a - b| / sqrt(max(var_a + var_b, {MIN_SAMPLE_VARIANCE:g} / spp)), variances "
              "from per-sample second moments, two-sided Student-t with min(spp) - 1 dof, "
              "alpha 0.01 with Sidak correction, passes if >= 99.75 % of pixel-channels "
              "pass",
    "variance": "variance of a pixel mean = (m2 - mean^2) / (spp - 1), m2 the mean of the "
                "squared samples (box filter: every sample belongs to one pixel)",
    "global_mrse": f"mean over pixels of sd(Y) / max(Y, {RSE_EPS:g}) of the global reference",
    "fractions": "sum of luminance Y (Rec. 709) of the term / sum Y(global)",
    "fraction_se": "standard error of f = sum Y(T) / sum Y(G) by the delta method, pixels "
                   "independent (box filter): se^2 = sum_pixels Var(Y(T - f G)) / "
                   "(sum Y(G))^2, Var(T - f G) = Var T - 2 f Cov(T, G) + f^2 Var G per "
                   "channel from the renders' per-sample second moments / (spp - 1); "
                   "luminance with the channels taken as fully correlated, "
                   "sd(Y) = sum_c w_c sd_c (an upper bound; exact for grey light). Exact "
                   "moments: the image, direct (emission + k = 1) and indirect (k >= 2) of "
                   "light_paths, the local renders' images; a term T inside such a parent P "
                   "(0 <= T <= P per sample: bounces, lobes, lights, Whitted, emission, "
                   "ambient, shadow leak) is given E[T^2] = (T/P) E[P^2] and E[T G] = "
                   "(T/P) E[P G] per pixel: exact when each sample's contribution goes all "
                   "to T or none of it, an upper bound when the share does not depend on "
                   "the sample's size. Terms from different renders are independent",
    "relmse_noise_removed": "mean(((x - r)^2 - Var x - Var r) / (r^2 + eps)), eps = "
                            f"{RELMSE_EPS:g}: relMSE with the renders' noise removed from "
                            "the numerator (E[(x - r)^2] = (x - y)^2 + Var x + Var r per "
                            "pixel for independent unbiased x, r of true y); the denominator "
                            "keeps the reference's noise (no exact identity: a first-order "
                            "estimate, still high where the reference's relative noise is "
                            "above ~10 %), clamped at 0",
    "rmse_noise_removed": "sqrt(max(mean((x - r)^2 - Var x - Var r), 0)): RMSE with the "
                          "renders' noise removed (same identity, exact in expectation)",
    "mae_noise_floor": "mean(sqrt(2 / pi) sqrt(Var x + Var r)): MAE has no such identity "
                       "(|.| is not linear in the noise), so this is its floor, the MAE of "
                       "a perfect model against this noise (gaussian noise)",
}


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


def _relmse_terms(xa: np.ndarray, ra: np.ndarray, eps: float) -> np.ndarray:
    if not (math.isfinite(eps) and eps > 0):
        raise PhongkitError(f"relMSE epsilon must be a positive number, got {eps}")
    return np.square(xa - ra) / (np.square(ra) + eps)


def relmse_map(x: np.ndarray, r: np.ndarray, eps: float = RELMSE_EPS) -> np.ndarray:
    """Relative squared error ``(x - r)^2 / (r^2 + eps)`` per pixel and channel
    (HxWx3, float32); ``eps = 1e-2`` by default."""
    return _relmse_terms(*_pair(x, r), eps).astype(np.float32)


# ------------------------------------------------------------------- scalar metrics


def relmse(x: np.ndarray, r: np.ndarray, eps: float = RELMSE_EPS) -> float:
    """Relative mean squared error ``mean((x - r)^2 / (r^2 + eps))`` over all pixels and
    channels; ``eps = 1e-2`` by default (keeps dark reference pixels from dominating)."""
    return float(_relmse_terms(*_pair(x, r), eps).mean())


def mae(x: np.ndarray, r: np.ndarray) -> float:
    """Mean absolute error ``mean(|x - r|)`` over all pixels and channels."""
    xa, ra = _pair(x, r)
    return float(np.abs(xa - ra).mean())


def rmse(x: np.ndarray, r: np.ndarray) -> float:
    """Root mean squared error ``sqrt(mean((x - r)^2))`` over all pixels and channels."""
    xa, ra = _pair(x, r)
    return float(np.sqrt(np.square(xa - ra).mean()))


def psnr_db(x: np.ndarray, r: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of the displayed (sRGB-encoded) images.

    ``PSNR = 10 log10(1 / mean((s(x) - s(r))^2))`` with ``s(v) = sRGB_OETF(clip(v, 0, 1))``
    (the sRGB transfer function, :func:`phongkit.colorimetry.srgb_encode`) and peak 1; the
    mean runs over all pixels and channels. Identical displayed images give ``math.inf``.
    """
    xa, ra = _pair(x, r)
    sx = colorimetry.srgb_encode(np.clip(xa, 0.0, 1.0))
    sr = colorimetry.srgb_encode(np.clip(ra, 0.0, 1.0))
    mse = float(np.square(sx - sr).mean())
    return math.inf if mse == 0.0 else float(-10.0 * math.log10(mse))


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
    """An image ``x`` and its reference ``r`` (validated once), with HDR-FLIP and CIEDE2000
    computed at most once each: the error maps a page shows and the numbers it states
    come from the same evaluation. :attr:`flip_reference` is ``r`` preprocessed for
    HDR-FLIP, for scoring other images against the same reference (the ladder)."""

    def __init__(self, x: np.ndarray, r: np.ndarray) -> None:
        self.x, self.r = _pair(x, r)

    @functools.cached_property
    def flip_reference(self) -> FlipReference:
        """``r`` preprocessed for :func:`flip` at :data:`DEFAULT_FLIP_EXPOSURE`."""
        return FlipReference(self.r, DEFAULT_FLIP_EXPOSURE)

    @functools.cached_property
    def flip(self) -> tuple[float, np.ndarray]:
        """``(mean, HxW map)`` of :func:`flip`."""
        return flip(self.x, self.r, reference=self.flip_reference)

    @functools.cached_property
    def delta_e2000(self) -> tuple[float, float, np.ndarray]:
        """``(mean, p95, HxW map)`` of :func:`delta_e2000`."""
        return delta_e2000(self.x, self.r)

    def summary(self) -> dict[str, float | None]:
        """Every metric of :data:`SUMMARY_METRICS` (see :func:`summary`)."""
        psnr = psnr_db(self.x, self.r)
        de_mean, de_p95, _ = self.delta_e2000
        return {
            "relmse": relmse(self.x, self.r),
            "mae": mae(self.x, self.r),
            "rmse": rmse(self.x, self.r),
            "psnr_db": None if math.isinf(psnr) else psnr,
            "flip": self.flip[0],
            "delta_e2000_mean": de_mean,
            "delta_e2000_p95": de_p95,
        }


def summary(x: np.ndarray, r: np.ndarray) -> dict[str, float | None]:
    """All scalar metrics of ``x`` against ``r`` with their defaults, JSON-ready.

    Keys (:data:`SUMMARY_METRICS`): ``relmse``, ``mae``, ``rmse``, ``psnr_db`` (``None``
    when the displayed images are identical, i.e. infinite PSNR, which JSON cannot hold),
    ``flip`` (HDR-FLIP mean), ``delta_e2000_mean`` and ``delta_e2000_p95`` (scale 1 / P99
    of the reference's luminance).
    """
    return ImagePair(x, r).summary()
