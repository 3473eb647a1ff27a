"""The decomposition of local - global into the terms the local model ignores.

Numpy only: it works on finished images (DESIGN.md 3.3). With linear RGB images

    ambient          A = ka Ia                       (the local render's ambient AOV)
    shadow           S = (local - A) - local_shadowed (light let through occluders)
    interreflection  R = global - direct             (light after more than one bounce)
    model            M = local_shadowed - direct     (classic form: the model's own difference;
                                                      physical form: noise, validated ~ 0)
    error            E = local - global = S + A - R + M
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import luminance, relmse, rmse

#: A pixel counts as shadowed when at least this fraction of the local model's
#: direct light there is occluded (S_Y > fraction * (local - A)_Y).
SHADOWED_PIXEL_THRESHOLD = 0.01
TERM_NAMES = ("ambient", "shadow", "interreflection", "error", "model")


@dataclass
class Terms:
    """Per-pixel terms (HxWx3, linear RGB) of the decomposition."""

    ambient: np.ndarray
    shadow: np.ndarray
    interreflection: np.ndarray
    error: np.ndarray
    model: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in TERM_NAMES}


def decompose(local: np.ndarray, ambient: np.ndarray, local_shadowed: np.ndarray,
              direct: np.ndarray, global_: np.ndarray) -> Terms:
    """The terms of DESIGN.md 3.3, in float64 so that E = S + A - R + M holds to rounding."""
    local, ambient, local_shadowed, direct, global_ = (
        np.asarray(a, dtype=np.float64) for a in (local, ambient, local_shadowed, direct, global_))
    return Terms(
        ambient=ambient,
        shadow=(local - ambient) - local_shadowed,
        interreflection=global_ - direct,
        error=local - global_,
        model=local_shadowed - direct,
    )


def fractions(terms: Terms, local: np.ndarray, global_: np.ndarray) -> dict[str, float]:
    """Luminance-weighted summaries, each a sum of Y over the image divided by sum Y(global).

    ``shadowed_pixel_fraction`` is the fraction of pixels where at least
    SHADOWED_PIXEL_THRESHOLD of the local direct light is occluded.
    """
    total = float(luminance(global_).sum())
    if total <= 0:
        total = float("nan")
    direct_local = luminance(np.asarray(local, dtype=np.float64) - terms.ambient)
    shadow_y = luminance(terms.shadow)
    shadowed = shadow_y > SHADOWED_PIXEL_THRESHOLD * np.maximum(direct_local, 1e-12)
    return {
        "indirect_fraction": float(luminance(terms.interreflection).sum()) / total,
        "shadow_leak_fraction": float(shadow_y.sum()) / total,
        "ambient_fraction": float(luminance(terms.ambient).sum()) / total,
        "model_fraction": float(luminance(terms.model).sum()) / total,
        "shadowed_pixel_fraction": float(shadowed.mean()),
    }


@dataclass
class AmbientFit:
    """The ambient intensity that brings the local render closest to the global one."""

    Ia: list[float]
    relmse_before: float
    relmse_after: float
    rmse_before: float
    rmse_after: float
    clamped: bool


def best_ambient(local: np.ndarray, ambient: np.ndarray, ka: np.ndarray,
                 global_: np.ndarray) -> AmbientFit:
    """Least squares per channel c of  base + ka Ia_c  against global, base = local - A:

        Ia_c* = sum(ka_c (global_c - base_c)) / sum(ka_c^2),   clamped to >= 0.

    It minimises the squared error (RMSE), not relMSE, which weights dark pixels
    more: both are reported before and after.
    """
    local, ambient, ka, global_ = (np.asarray(a, dtype=np.float64)
                                   for a in (local, ambient, ka, global_))
    base = local - ambient
    numerator = (ka * (global_ - base)).sum(axis=(0, 1))
    denominator = (ka * ka).sum(axis=(0, 1))
    Ia = np.where(denominator > 0, numerator / np.where(denominator > 0, denominator, 1), 0.0)
    clamped = bool((Ia < 0).any())
    Ia = np.maximum(Ia, 0.0)
    fitted = base + ka * Ia
    return AmbientFit(Ia=[float(v) for v in Ia], relmse_before=relmse(local, global_),
                      relmse_after=relmse(fitted, global_), rmse_before=rmse(local, global_),
                      rmse_after=rmse(fitted, global_), clamped=clamped)
