"""The image metrics' registry: one :class:`Metric` record per metric (standard library only).

Everything that names, explains, judges or computes an image metric reads this table:
metrics.json's ``formulas`` and ``local_vs_global`` numbers (:data:`FORMULAS`,
:meth:`phongkit.metrics.ImagePair.summary`), the report's numbers table, ``phongkit
diff`` (its ``--metric`` choices and help, what it prints), :mod:`phongkit.testing` (the
thresholds, the rule, its docstring's table, held to this one by a test) and the pytest
plugin. Adding a metric is one :func:`register` call (docs/design.md 3.4).

This module imports neither numpy nor Mitsuba, so the command line can build its
options from it before it has parsed them. A metric's ``value`` and ``error_map`` are
functions of a :class:`phongkit.metrics.ImagePair` (``pair.x`` the image under test,
``pair.r`` the reference, both HxWx3 float64, validated and finite); they run only when
a comparison asks for that metric.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from phongkit.errors import PhongkitError

__all__ = [
    "DEFAULT_FLIP_EXPOSURE",
    "FORMULAS",
    "GLOBAL",
    "MIN_SAMPLE_VARIANCE",
    "METRICS",
    "Metric",
    "PER_PIXEL",
    "RELMSE_EPS",
    "RSE_EPS",
    "choices",
    "help_text",
    "register",
    "resolve",
    "summary_metrics",
    "unregister",
]

#: epsilon of relMSE, in squared radiance units (docs/design.md 3.4).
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

#: A per-pixel metric gives every pixel an error; a global one is one number per image.
PER_PIXEL, GLOBAL = "per-pixel", "global"

Pair = Any  # a phongkit.metrics.ImagePair (not imported: it needs numpy)


@dataclass(frozen=True)
class Metric:
    """One image metric.

    Attributes:
        name: what ``phongkit diff --metric`` and :func:`phongkit.testing.compare_images`
            call it.
        label: how pages and ``phongkit diff`` label its value.
        formula: its definition, as metrics.json, the report and the docs state it
            (``x`` the image under test, ``r`` the reference).
        kind: :data:`PER_PIXEL` (a pixel fails when its error exceeds the threshold) or
            :data:`GLOBAL` (the one value is compared with the threshold).
        fail: the default fail threshold of the testing kit.
        error_map: ``pair -> HxW`` error per pixel: the per-pixel metric itself, or for a
            global metric the map that locates its worst pixel.
        value: ``pair -> float``, a global metric's value (None for per-pixel ones).
        higher_is_better: fails *below* its threshold (PSNR).
        aliases: other names it answers to.
        summary_key: its key in metrics.json's ``local_vs_global`` (and ``formulas``) and
            a row of the report's numbers table; None when comparisons do not report it.
        fmt: how pages format the value (see the report's number formats).
        unit: printed after values and thresholds (``" dB"``).
        costly: seconds on a large image (HDR-FLIP, CIEDE2000): ``phongkit diff``
            computes it only when asked.
    """

    name: str
    label: str
    formula: str
    kind: str
    fail: float
    error_map: Callable[[Pair], Any]
    value: Callable[[Pair], float] | None = None
    higher_is_better: bool = False
    aliases: tuple[str, ...] = ()
    summary_key: str | None = None
    fmt: str = "sig4"
    unit: str = ""
    costly: bool = False

    def __post_init__(self) -> None:
        if self.kind not in (PER_PIXEL, GLOBAL):
            raise PhongkitError(f"metric {self.name!r}: kind must be {PER_PIXEL!r} or "
                                f"{GLOBAL!r}, got {self.kind!r}")
        if (self.kind == GLOBAL) != (self.value is not None):
            raise PhongkitError(f"metric {self.name!r}: a global metric has a value "
                                "function, a per-pixel one has none")

    @property
    def is_global(self) -> bool:
        return self.kind == GLOBAL


#: name -> Metric, in the order pages and ``phongkit diff`` list them.
METRICS: dict[str, Metric] = {}

#: metrics.json's ``formulas``: every number a comparison reports, with its definition
#: (the summary metrics' entries are added by :func:`register`).
FORMULAS: dict[str, str] = {}

_ALIASES: dict[str, str] = {}


def register(metric: Metric) -> Metric:
    """Add ``metric`` to the table (its name and aliases must be new); returns it.

    Parameters
    ----------
    metric
        The new metric's record.

    Returns
    -------
    Metric
        ``metric``.

    Raises
    ------
    PhongkitError
        Its name, an alias or its summary key is taken.
    """
    taken = [n for n in (metric.name, *metric.aliases) if n in METRICS or n in _ALIASES]
    if metric.summary_key in FORMULAS:
        taken.append(metric.summary_key)
    if taken:
        raise PhongkitError(f"metric name {taken[0]!r} is taken; choose another")
    METRICS[metric.name] = metric
    _ALIASES.update({alias: metric.name for alias in metric.aliases})
    if metric.summary_key is not None:
        FORMULAS[metric.summary_key] = metric.formula
    return metric


def unregister(name: str) -> None:
    """Remove a metric added by :func:`register` (tests add and remove their own)."""
    metric = METRICS.pop(name)
    for alias in metric.aliases:
        _ALIASES.pop(alias, None)
    if metric.summary_key is not None:
        FORMULAS.pop(metric.summary_key, None)


def resolve(name: str) -> Metric:
    """The metric called ``name`` or one of its aliases (case does not matter).

    Parameters
    ----------
    name
        A metric's name or alias.

    Returns
    -------
    Metric
        Its record in :data:`METRICS`.

    Raises
    ------
    PhongkitError
        An unknown metric (the message lists the known ones).
    """
    key = str(name).lower()
    metric = METRICS.get(_ALIASES.get(key, key))
    if metric is None:
        raise PhongkitError(f"unknown metric {name!r}; use one of {', '.join(METRICS)}")
    return metric


def choices() -> list[str]:
    """Every name and alias :func:`resolve` accepts."""
    return [*METRICS, *_ALIASES]


def summary_metrics() -> Iterator[Metric]:
    """The metrics a comparison reports (metrics.json's ``local_vs_global``), in order."""
    return (m for m in METRICS.values() if m.summary_key is not None)


def help_text() -> str:
    """One line of every metric for ``--metric`` help texts."""
    def names(kind: str) -> str:
        return " | ".join(m.name for m in METRICS.values() if m.kind == kind)

    return f"{names(PER_PIXEL)} (per pixel) or {names(GLOBAL)} (global)"


# ------------------------------------------------------------------------- the table

def _abs_map(p: Pair) -> Any:
    return p.max_abs_map()


register(Metric(
    "abs", "max |x - r|", "max_c |x - r|", PER_PIXEL, 1e-6, _abs_map,
    aliases=("absolute",)))
register(Metric(
    "rel", "max relative error", f"max_c |x - r| / (|r| + {RELMSE_EPS:g})", PER_PIXEL, 1e-6,
    lambda p: p.max_rel_map(), aliases=("relative",)))
register(Metric(
    "relmse", "relMSE per pixel", f"mean_c (x - r)^2 / (r^2 + {RELMSE_EPS:g})", PER_PIXEL,
    1e-6, lambda p: p.mean_relmse_map(), aliases=("relmse_map",)))
register(Metric(
    "mean_relmse", "relMSE", f"mean((x - r)^2 / (r^2 + eps)), eps = {RELMSE_EPS:g}", GLOBAL,
    1e-4, lambda p: p.mean_relmse_map(), value=lambda p: p.relmse(), summary_key="relmse"))
register(Metric(
    "mae", "MAE", "mean(|x - r|)", GLOBAL, 1e-3, _abs_map, value=lambda p: p.mae(),
    summary_key="mae"))
register(Metric(
    "rmse", "RMSE", "sqrt(mean((x - r)^2))", GLOBAL, 1e-3, _abs_map, value=lambda p: p.rmse(),
    summary_key="rmse"))
register(Metric(
    "psnr", "PSNR (dB)", "10 log10(1 / mean((srgb(x) - srgb(r))^2)), images clamped to "
    "[0, 1]", GLOBAL, 40.0, _abs_map, value=lambda p: p.psnr_db(), higher_is_better=True,
    aliases=("psnr_db",), summary_key="psnr_db", fmt="db", unit=" dB"))
register(Metric(
    "flip", "HDR-FLIP mean", "HDR-FLIP mean, exposures pinned to "
    f"[{DEFAULT_FLIP_EXPOSURE[0]:g}, {DEFAULT_FLIP_EXPOSURE[1]:g}] stops", GLOBAL, 0.01,
    lambda p: p.flip[1], value=lambda p: p.flip[0], summary_key="flip", costly=True))
register(Metric(
    "delta_e", "CIEDE2000 mean", "CIEDE2000 of linear sRGB -> XYZ -> Lab (D65), both scaled "
    "by 1/P99(Y_ref)", GLOBAL, 1.0, lambda p: p.delta_e2000[2],
    value=lambda p: p.delta_e2000[0], aliases=("delta_e2000", "ciede2000"),
    summary_key="delta_e2000_mean", costly=True))
# 2.3: about one just-noticeable colour difference.
register(Metric(
    "delta_e_p95", "CIEDE2000 95th pct", "95th percentile of the same per-pixel CIEDE2000",
    GLOBAL, 2.3, lambda p: p.delta_e2000[2], value=lambda p: p.delta_e2000[1],
    summary_key="delta_e2000_p95", costly=True))

FORMULAS.update({
    "delta_e2000": METRICS["delta_e"].formula,  # the key metrics.json files have used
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
})
