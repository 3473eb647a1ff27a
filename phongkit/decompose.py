"""The decomposition of local - global into the terms the local model ignores.

Numpy only: it works on finished images (DESIGN.md 3.3, 3.5). With linear RGB images

    ambient          A = ka Ia                        (the local render's ambient AOV)
    shadow           S = (local - A) - local_shadowed (light let through occluders)
    interreflection  R = the k >= 2 channels of light_paths (light after more than one
                         bounce; = global - direct, exactly per sample)
    model            M = local_shadowed - direct      (classic form: the model's own
                                                       difference; physical form: noise)
    error            E = local - global = S + A - R + M

and the global render's light-path channels split R further: by bounce, by the lobe at
the first vertex and by light. Every summary is a luminance-weighted fraction of the
global image; where the global image is black a fraction is undefined: ``None``, with the
reason in :data:`UNDEFINED_REASON`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import luminance, relmse, rmse

#: A pixel counts as shadowed when at least this fraction of the local model's
#: direct light there is occluded (S_Y > fraction * (local - A)_Y).
SHADOWED_PIXEL_THRESHOLD = 0.01
TERM_NAMES = ("ambient", "shadow", "interreflection", "error", "model")
LOBES = ("diffuse", "glossy", "transmission")
UNDEFINED_REASON = ("the global render is black (no light reaches the camera), so fractions "
                    "of its luminance are undefined")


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
              direct: np.ndarray, global_: np.ndarray,
              interreflection: np.ndarray | None = None) -> Terms:
    """The terms of DESIGN.md 3.3, in float64 so that E = S + A - R + M holds to rounding.

    ``interreflection``: R from the k >= 2 channels of the global render (default
    ``global_ - direct``, for two separate renders).
    """
    local, ambient, local_shadowed, direct, global_ = (
        np.asarray(a, dtype=np.float64) for a in (local, ambient, local_shadowed, direct, global_))
    R = global_ - direct if interreflection is None else np.asarray(interreflection, np.float64)
    return Terms(
        ambient=ambient,
        shadow=(local - ambient) - local_shadowed,
        interreflection=R,
        error=local - global_,
        model=local_shadowed - direct,
    )


class Fractions:
    """Sums of luminance as fractions of the global image's: ``of(image)``."""

    def __init__(self, global_: np.ndarray) -> None:
        self.total = float(luminance(global_).sum())

    @property
    def defined(self) -> bool:
        return self.total > 0

    def of(self, image: np.ndarray) -> float | None:
        return float(luminance(image).sum()) / self.total if self.defined else None


def fractions(terms: Terms, local: np.ndarray, global_: np.ndarray) -> dict[str, object]:
    """Luminance-weighted summaries, each a sum of Y over the image divided by sum Y(global).

    ``shadowed_pixel_fraction`` is the fraction of pixels where at least
    SHADOWED_PIXEL_THRESHOLD of the local direct light is occluded.
    """
    f = Fractions(global_)
    direct_local = luminance(np.asarray(local, dtype=np.float64) - terms.ambient)
    shadow_y = luminance(terms.shadow)
    shadowed = shadow_y > SHADOWED_PIXEL_THRESHOLD * np.maximum(direct_local, 1e-12)
    result: dict[str, object] = {
        "indirect_fraction": f.of(terms.interreflection),
        "shadow_leak_fraction": f.of(terms.shadow),
        "ambient_fraction": f.of(terms.ambient),
        "model_fraction": f.of(terms.model),
        "shadowed_pixel_fraction": float(shadowed.mean()),
    }
    if not f.defined:
        result["undefined"] = UNDEFINED_REASON
    return result


def path_fractions(channels: dict[str, np.ndarray], global_: np.ndarray,
                   bounces: int) -> dict[str, object]:
    """What the global render's light-path channels say: per bounce, per lobe, Whitted.

    ``per_bounce[j]`` is bounce j + 1 (the last one: every longer path);
    ``per_lobe[direct|indirect][lobe]`` the split at the first scattering vertex.
    """
    f = Fractions(global_)
    return {
        "emission_fraction": f.of(channels["emission"]),
        "per_bounce": [f.of(channels[f"bounce.{k}"]) for k in range(1, bounces + 1)],
        "per_lobe": {kind: {lobe: f.of(channels[f"{kind}.{lobe}"]) for lobe in LOBES}
                     for kind in ("direct", "indirect")},
        "whitted_fraction": f.of(channels["whitted"]),
    }


def per_light(channels: dict[str, np.ndarray], keys: list[str], local_lights: dict,
              shadowed_lights: dict, global_: np.ndarray) -> dict[str, dict]:
    """Per light KEY: its direct and indirect share of the global image (light_paths'
    ``light.KEY.*``) and the direct light the local model leaks through its shadows,
    S_KEY = (diffuse + specular).KEY of local - the same of local_shadowed (sum_KEY S_KEY = S).
    """
    f = Fractions(global_)
    rows = {}
    for key in keys:
        leak = sum(local_lights[f"{term}.{key}"] - shadowed_lights[f"{term}.{key}"]
                   for term in ("diffuse", "specular"))
        rows[key] = {"direct": f.of(channels[f"light.{key}.direct"]),
                     "indirect": f.of(channels[f"light.{key}.indirect"]),
                     "shadow_leak": f.of(np.asarray(leak, dtype=np.float64))}
    return rows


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
