"""The decomposition of local - global into the terms the local model ignores.

Numpy only: it works on finished images (docs/design.md 3.3, 3.5). With linear RGB images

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
reason in :data:`UNDEFINED_REASON`. With the renders' second moments
(:class:`StandardErrors`) every fraction ``x`` comes with its standard error ``x_se``
(docs/design.md 3.8).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .metrics import luminance, ratio_standard_error, relmse, rmse

#: A pixel counts as shadowed when at least this fraction of the local model's
#: direct light there is occluded (S_Y > fraction * (local - A)_Y).
SHADOWED_PIXEL_THRESHOLD = 0.01
#: ... among the pixels whose local direct light is above this fraction of the image's
#: brightest (relative, so the count does not change when every light is scaled alike):
#: below it a pixel is unlit and float rounding would decide.
UNLIT_FRACTION = 1e-9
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
    """The terms of docs/design.md 3.3, in float64 so that E = S + A - R + M holds to rounding.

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


# ----------------------------------------------------------------------
#  Standard errors (docs/design.md 3.8)
# ----------------------------------------------------------------------

@dataclass
class Parent:
    """A quantity P whose per-sample second moment a render measured: its pixel mean,
    ``m2 = E[P^2]``, ``m_global = E[P G]`` when it comes from the global render G (else
    ``None``: an independent render) and the render's spp."""

    mean: np.ndarray
    m2: np.ndarray
    m_global: np.ndarray | None
    spp: int

    @functools.cached_property
    def lit_mean(self) -> tuple[np.ndarray, np.ndarray]:
        """Where P is positive, and its mean with 1 where it is not (what a term's share
        of it divides by), once for all the fractions that lie inside it."""
        lit = self.mean > 0
        return lit, np.where(lit, self.mean, 1)


#: A piece of a term: (sign, its pixel means, the parent it lies inside).
Piece = tuple[int, np.ndarray, Parent]


class StandardErrors:
    """Standard errors of fractions of the global image, from the renders' moments.

    light_paths measures E[G^2], E[D^2] and E[I^2] of the image G = D + I, its direct
    part D (emission + k = 1) and indirect part I (k >= 2), so E[D I] = (E[G^2] - E[D^2]
    - E[I^2]) / 2 and every variance and covariance of D, I, G is exact. A term T that
    lies inside a parent P (0 <= T <= P per sample) is given E[T^2] = (T/P) E[P^2] and
    E[T G] = (T/P) E[P G] per pixel: exact when each sample's contribution goes all to T
    or none of it, an upper bound when the share does not depend on the sample's size.
    """

    def __init__(self, global_: np.ndarray, direct: np.ndarray, indirect: np.ndarray,
                 m2: dict[str, np.ndarray], spp: int) -> None:
        G, D, I = (np.asarray(a, dtype=np.float64) for a in (global_, direct, indirect))
        m2_image, m2_direct, m2_indirect = (np.asarray(m2[f"m2.{name}"], dtype=np.float64)
                                            for name in ("image", "direct", "indirect"))
        m_di = (m2_image - m2_direct - m2_indirect) / 2
        self.G = Parent(G, m2_image, m2_image, spp)
        self.D = Parent(D, m2_direct, m2_direct + m_di, spp)
        self.I = Parent(I, m2_indirect, m2_indirect + m_di, spp)
        self._var_g = np.maximum(self.G.m2 - self.G.mean ** 2, 0) / (self.G.spp - 1)

    @staticmethod
    def independent(mean: np.ndarray, m2: np.ndarray, spp: int) -> Parent:
        """The image of another render (a local one) as a parent: independent of G."""
        return Parent(np.asarray(mean, np.float64), np.asarray(m2, np.float64), None, spp)

    def se(self, *pieces: Piece) -> float | None:
        """The standard error of sum Y(T) / sum Y(G), T = sum of sign * piece; pieces from
        different renders (independent: their variances add)."""
        var_t = np.zeros(self.G.mean.shape)
        cov = np.zeros(self.G.mean.shape)
        for sign, T, parent in pieces:
            if parent.spp < 2:
                return None
            T = np.asarray(T, dtype=np.float64)
            lit, mean = parent.lit_mean
            share = np.where(lit, np.clip(T / mean, 0, 1), 0)
            var_t += np.maximum(share * parent.m2 - T * T, 0) / (parent.spp - 1)
            if parent.m_global is not None:
                cov += sign * (share * parent.m_global - T * self.G.mean) / (parent.spp - 1)
        term = sum(sign * np.asarray(T, np.float64) for sign, T, _ in pieces)
        return ratio_standard_error(term, self.G.mean, var_t, self._var_g, cov)


def with_errors(values: dict[str, object], errors: dict[str, object] | None
                ) -> dict[str, object]:
    """``values`` with a ``KEY_se`` after each KEY that ``errors`` has (None: none)."""
    if errors is None:
        return values
    result: dict[str, object] = {}
    for key, value in values.items():
        result[key] = value
        if key in errors:
            result[f"{key}_se"] = errors[key]
    return result


def fractions(terms: Terms, local: np.ndarray, global_: np.ndarray,
              errors: StandardErrors | None = None, local_parent: Parent | None = None,
              shadowed_parent: Parent | None = None) -> dict[str, object]:
    """Luminance-weighted summaries, each a sum of Y over the image divided by sum Y(global).

    ``shadowed_pixel_fraction`` is the fraction of pixels where at least
    SHADOWED_PIXEL_THRESHOLD of the local direct light is occluded, among the lit ones
    (UNLIT_FRACTION): a count that does not change when every light is scaled alike.
    With ``errors`` and the local renders' images as parents (``local_parent``: local,
    ``shadowed_parent``: local_shadowed) each luminance fraction gets its ``_se``.
    """
    f = Fractions(global_)
    direct_local = luminance(np.asarray(local, dtype=np.float64) - terms.ambient)
    shadow_y = luminance(terms.shadow)
    lit = direct_local > UNLIT_FRACTION * max(float(direct_local.max()), 0.0)
    shadowed = lit & (shadow_y > SHADOWED_PIXEL_THRESHOLD * direct_local)
    result: dict[str, object] = {
        "indirect_fraction": f.of(terms.interreflection),
        "shadow_leak_fraction": f.of(terms.shadow),
        "ambient_fraction": f.of(terms.ambient),
        "model_fraction": f.of(terms.model),
        "shadowed_pixel_fraction": float(shadowed.mean()),
    }
    se = None
    if errors is not None and local_parent is not None and shadowed_parent is not None:
        direct = shadowed_parent.mean - terms.model  # M = local_shadowed - direct
        se = {"indirect_fraction": errors.se((1, terms.interreflection, errors.I)),
              "shadow_leak_fraction": errors.se((1, terms.shadow, local_parent)),
              "ambient_fraction": errors.se((1, terms.ambient, local_parent)),
              "model_fraction": errors.se((1, shadowed_parent.mean, shadowed_parent),
                                          (-1, direct, errors.D))}
    result = with_errors(result, se)
    if not f.defined:
        result["undefined"] = UNDEFINED_REASON
    return result


def _bounce_parent(errors: StandardErrors, k: int) -> Parent:
    return errors.D if k <= 1 else errors.I


def path_fractions(channels: dict[str, np.ndarray], global_: np.ndarray,
                   bounces: int, errors: StandardErrors | None = None) -> dict[str, object]:
    """What the global render's light-path channels say: per bounce, per lobe, Whitted.

    ``per_bounce[j]`` is bounce j + 1 (the last one: every longer path);
    ``per_lobe[direct|indirect][lobe]`` the split at the first scattering vertex. With
    ``errors``: ``per_bounce_se``, ``per_lobe_se`` and the others' ``_se``.
    """
    f = Fractions(global_)
    kinds = {"direct": 1, "indirect": 2}
    result = {
        "emission_fraction": f.of(channels["emission"]),
        "per_bounce": [f.of(channels[f"bounce.{k}"]) for k in range(1, bounces + 1)],
        "per_lobe": {kind: {lobe: f.of(channels[f"{kind}.{lobe}"]) for lobe in LOBES}
                     for kind in kinds},
        "whitted_fraction": f.of(channels["whitted"]),
    }
    se = None
    if errors is not None:
        se = {"emission_fraction": errors.se((1, channels["emission"], errors.D)),
              "per_bounce": [errors.se((1, channels[f"bounce.{k}"], _bounce_parent(errors, k)))
                             for k in range(1, bounces + 1)],
              "per_lobe": {kind: {lobe: errors.se((1, channels[f"{kind}.{lobe}"],
                                                   _bounce_parent(errors, k)))
                                  for lobe in LOBES} for kind, k in kinds.items()},
              "whitted_fraction": errors.se((1, channels["whitted"], errors.G))}
    return with_errors(result, se)


def per_light(channels: dict[str, np.ndarray], keys: list[str], local_lights: dict,
              shadowed_lights: dict, global_: np.ndarray,
              errors: StandardErrors | None = None,
              local_parent: Parent | None = None) -> dict[str, dict]:
    """Per light KEY: its direct and indirect share of the global image (light_paths'
    ``light.KEY.*``) and the direct light the local model leaks through its shadows,
    S_KEY = (diffuse + specular).KEY of local - the same of local_shadowed (sum_KEY S_KEY = S).
    With ``errors`` (and ``local_parent``, the local image): ``direct_se``, ...
    """
    f = Fractions(global_)
    rows = {}
    for key in keys:
        leak = np.asarray(sum(local_lights[f"{term}.{key}"] - shadowed_lights[f"{term}.{key}"]
                              for term in ("diffuse", "specular")), dtype=np.float64)
        direct, indirect = (channels[f"light.{key}.{kind}"] for kind in ("direct", "indirect"))
        row = {"direct": f.of(direct), "indirect": f.of(indirect), "shadow_leak": f.of(leak)}
        se = None
        if errors is not None and local_parent is not None:
            se = {"direct": errors.se((1, direct, errors.D)),
                  "indirect": errors.se((1, indirect, errors.I)),
                  "shadow_leak": errors.se((1, leak, local_parent))}
        rows[key] = with_errors(row, se)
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
