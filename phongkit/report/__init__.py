"""The comparison as an HTML page: ``write_report(comparisons, out_dir)``.

The report presents finished comparisons and never renders (docs/design.md 5). For each
comparison it writes ``out_dir/<scene>/``: the comparison's own files
(:meth:`~phongkit.comparison.Comparison.save`: the EXRs, ``terms/*.exr``, ``metrics.json``),
``images/*.png`` and ``*.svg`` made from them, and ``index.html``. With more than one scene
(or a failed one) it also writes ``out_dir/index.html`` linking the pages, with a bar plot
of every scene's energy fractions and the scenes that failed with their errors.

The pages are self-contained: CSS and the viewer and live-panel scripts are inline, the
pictures lie beside the page, nothing is fetched from the network. Every number taken
from ``metrics.json`` carries ``data-metric="<dotted key>"`` and ``data-value="<its JSON>"``
so that tools (and the tests) can check the page against the file.

Every file is written into a temporary folder beside its destination and then renamed
into place, the page last: an interrupted report leaves no half-written file.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from markupsafe import Markup, escape

from .. import __version__
from .. import metrics as mx
from ..arguments import command_line
from ..errors import PhongkitError
from ..files import atomic_write, check_output_tree, staged_folder
from ..progress import Progress
from . import images as im
from . import live

if TYPE_CHECKING:  # the report only reads finished comparisons
    import jinja2

    from ..comparison import Comparison

__all__ = ["ReportWriter", "comparison_command", "page_files", "unique_names", "write_index",
           "write_page", "write_report", "write_scene_page"]

TEMPLATES = Path(__file__).resolve().parent / "templates"
CSS = Path(__file__).resolve().parent / "report.css"

#: The decomposition row, in the order a reader adds them up: E = S + A - R (+ M).
TERM_ROWS = (
    ("ambient", "ambient A", "A = ka \u00b7 Ia", "the local model's stand-in for bounced light",
     "decomposition.ambient_fraction"),
    ("shadow", "shadow S (leaked light)", "S = (local \u2212 A) \u2212 local_shadowed",
     "direct light the local model lets through occluders",
     "decomposition.shadow_leak_fraction"),
    ("interreflection", "interreflection R", "R = global \u2212 direct",
     "light after more than one bounce, missing from the local model",
     "decomposition.indirect_fraction"),
    ("error", "error E", "E = local \u2212 global = S + A \u2212 R + M",
     "what is left: red where local is too bright, blue where too dark", None),
)
MODEL_ROW = ("model", "model M", "M = local_shadowed \u2212 direct",
             "the classic form's own difference from the physical BRDF",
             "decomposition.model_fraction")

#: The Phong terms of the local render (its AOVs) and what each computes.
PHONG_FORMULAS = {
    "ambient": "ka \u00b7 Ia",
    "diffuse": "kd/\u03c0 \u00b7 max(0, n\u00b7l) \u00b7 E",
    "specular": "ks (\u03b1+2)/(2\u03c0) max(0, r\u00b7v)^\u03b1 max(0, n\u00b7l) E",
    "emission": "Le",
}
PHONG_FORMULAS_CLASSIC = {
    **PHONG_FORMULAS,
    "diffuse": "a(d)/\u03c0 \u00b7 kd max(0, n\u00b7l) Id",
    "specular": "a(d)/\u03c0 \u00b7 ks max(0, r\u00b7v)^\u03b1 Is",
}

FILE_NOTES = {
    "local": "local Phong render (AOVs ambient, diffuse, specular, emission, ka; variance)",
    "local_shadowed": "local Phong with shadow rays, no ambient (variance)",
    "direct": "emission + the k = 1 channels of the global render: Mitsuba path at "
              "max_depth=2 (variance)",
    "global": "light_paths (Mitsuba's path, bitwise), max_depth=-1: the reference, with its "
              "light-path channels as layers (variance)",
    "local_ao": "local Phong with shadow rays and ambient occlusion (AOV ao): the ladder's "
                "ambient-occlusion rung",
    "terms/ambient": "term A", "terms/shadow": "term S", "terms/interreflection": "term R",
    "terms/error": "term E = local \u2212 global", "terms/model": "term M",
}


#: The difference maps of a scene page, ``images/diff_KEY.png`` (see _difference_pictures).
DIFFERENCE_KEYS = ("abs", "signed", "flip", "de2000")


def page_files(bounces: int) -> list[str]:
    """Every file :func:`write_scene_page` may write into a scene's folder beside the
    comparison's own (:func:`phongkit.comparison.output_files`), relative to it: what the
    CLI checks before the first render. ``bounces``: the comparison's bounce channels."""
    from ..ladder import rung_ids
    from ..techniques import TECHNIQUES

    pictures = ([t.name for t in TECHNIQUES.values() if t.file is not None]
                + [f"diff_{key}" for key in DIFFERENCE_KEYS]
                + [f"term_{row[0]}" for row in (*TERM_ROWS, MODEL_ROW)]
                + [f"phong_{aov}" for aov in PHONG_FORMULAS]
                + [f"ladder_{rung}" for rung in rung_ids(bounces)])
    return (["index.html", "images/histogram.svg", "images/ladder.svg"]
            + [f"images/{name}.png" for name in pictures])


# ======================================================================
#  Public API
# ======================================================================

def write_report(comparisons: Sequence[Comparison], out_dir: str | os.PathLike, *,
                 failures: dict[str, str] | None = None, command: str | None = None,
                 progress: Progress | None = None) -> Path:
    """Write one page per comparison into ``out_dir/<scene>/`` and, when there are
    several scenes (failures included), ``out_dir/index.html``.

    Parameters
    ----------
    comparisons
        The comparisons, from :func:`phongkit.comparison.compare`.
    out_dir
        The report's folder.
    failures
        Maps a scene (as the user named it) to the error that stopped it; they are
        listed on the index.
    command
        The command line that regenerates the report (shown on every page; default: one
        derived from the comparisons' settings).
    progress
        Called as the pages are written (:mod:`phongkit.progress`).

    Returns
    -------
    Path
        The page to open: the index when there is one, else the scene's page.

    Raises
    ------
    PhongkitError
        No comparison and no failure, or a folder that cannot be written.
    """
    failures = dict(failures or {})
    comparisons = list(comparisons)
    if not comparisons and not failures:
        raise PhongkitError("write_report needs at least one comparison")
    writer = ReportWriter(out_dir, n_scenes=len(comparisons) + len(failures),
                          command=command or comparison_command(comparisons, out_dir))
    for scene, error in failures.items():
        writer.failed(scene, error)
    for i, comparison in enumerate(comparisons):
        if progress:
            progress(f"report {comparison.scene.name}", i, len(comparisons))
        writer.add(comparison)
    if progress:
        progress("report", len(comparisons), len(comparisons))
    return writer.page


class ReportWriter:
    """A report written scene by scene: each page as soon as its comparison is done and,
    for several scenes, the index rewritten after each, listing the pages that exist and
    the scenes that failed. An error on one scene loses nothing written before it."""

    def __init__(self, out_dir: str | os.PathLike, *, n_scenes: int, command: str) -> None:
        self.out = Path(out_dir)
        check_output_tree(self.out)
        self.with_index = n_scenes > 1
        self.command = command
        self.comparisons: list[Comparison] = []
        self.pages: list[Path] = []
        self.failures: dict[str, str] = {}

    @property
    def page(self) -> Path:
        """The page to open: the index when there is one, else the scene's page."""
        return self.out / "index.html" if self.with_index else self.pages[0]

    def add(self, comparison: Comparison) -> Path:
        """Write ``comparison``'s page (and the index); returns the page."""
        name = unique_names(_scene_names([*self.comparisons, comparison]))[-1]
        page = write_scene_page(comparison, self.out / name, command=self.command,
                                index_href="../index.html" if self.with_index else None)
        self.comparisons.append(comparison)
        self.pages.append(page)
        self._index()
        return page

    def failed(self, scene: str, error: str) -> None:
        """Record a scene that could not be compared; the index lists it."""
        self.failures[scene] = error
        self._index()

    def _index(self) -> None:
        if self.with_index:
            write_index(self.comparisons, self.out, pages=self.pages, failures=self.failures,
                        command=self.command)


def write_scene_page(comparison: Comparison, directory: str | os.PathLike, *,
                     command: str | None = None, index_href: str | None = None) -> Path:
    """Save ``comparison`` into ``directory`` and write its page there; returns the page.

    Parameters
    ----------
    comparison
        A comparison from :func:`phongkit.comparison.compare`.
    directory
        The scene's folder.
    command
        The command line shown on the page (default: one derived from the comparison).
    index_href
        A link from the page back to an index page (``None``: no link).

    Returns
    -------
    Path
        The page, ``directory/index.html``.

    Raises
    ------
    PhongkitError
        A folder or file that cannot be written (checked before anything is).
    """
    out = Path(directory)
    check_output_tree(out)
    comparison.save(out)
    return write_page(comparison, out, command=command, index_href=index_href)


def write_page(comparison: Comparison, directory: str | os.PathLike, *,
               command: str | None = None, index_href: str | None = None) -> Path:
    """Write the page of ``comparison``, saved into ``directory`` already
    (:meth:`~phongkit.comparison.Comparison.save`); returns the page."""
    out = Path(directory)
    command = command or comparison_command([comparison], out.parent)
    with _staging(out) as staging:
        context = _scene_context(comparison, staging)
        context.update(command=command, cwd=os.getcwd(), index_href=index_href,
                       live=live.panel(comparison, context["exposure"]))
        _write_text(staging / "index.html", _render("scene.html", context))
    return out / "index.html"


def write_index(comparisons: Sequence[Comparison], out_dir: str | os.PathLike, *,
                pages: Sequence[Path] | None = None, failures: dict[str, str] | None = None,
                command: str | None = None) -> Path:
    """The index page linking every scene's page, with the energy-fraction bars and
    the failed scenes and their errors."""
    out = Path(out_dir)
    check_output_tree(out)
    comparisons = list(comparisons)
    names = unique_names(_scene_names(comparisons))
    pages = list(pages) if pages is not None else [out / n / "index.html" for n in names]
    rows = []
    for comparison, name, page in zip(comparisons, names, pages):
        m = comparison.metrics
        href = Path(os.path.relpath(page, out)).as_posix()
        rows.append({"name": name, "href": href, "folder": Path(href).parent.as_posix(),
                     "thumb": Path(href).parent.as_posix() + "/images/global.png",
                     "m": _metric_function(m),
                     "validation": _validation(m)})
    with _staging(out) as staging:
        plot = None
        if comparisons:
            plot = "fractions.svg"
            _write_text(staging / plot, im.fractions_svg(
                names, [c.metrics["decomposition"] for c in comparisons]))
        context = {"rows": rows, "failures": failures or {}, "plot": plot,
                   "command": command or comparison_command(comparisons, out),
                   "cwd": os.getcwd(), "version": __version__,
                   "n_total": len(rows) + len(failures or {})}
        _write_text(staging / "index.html", _render("index.html", context))
    return out / "index.html"


# ======================================================================
#  The command that regenerates a report
# ======================================================================

def comparison_command(comparisons: Sequence[Comparison], out_dir: str | os.PathLike) -> str:
    """The ``phongkit report`` command line that renders these comparisons again, from
    their settings (built by :func:`phongkit.arguments.command_line`)."""
    scenes = [c.metrics.get("scene_path") or c.scene.path for c in comparisons]
    options: dict[str, object] = {}
    if comparisons:
        m = comparisons[0].metrics
        w, h = m["resolution"]
        target = (m.get("noise") or {}).get("target")
        options = {"res": f"{w}x{h}", "spp": m["spp"]["local"],
                   "noise": target, "global_spp": None if target else m["spp"]["global"],
                   "seed": m["seed"], "variant": m["variant"]}
        materials = getattr(comparisons[0].scene, "materials", "original")
        options["materials"] = materials if materials != "original" else None
        options["define"] = [f"{k}={v}" for k, v in m.get("scene_parameters", {}).items()]
        options["sensor"] = m.get("sensor") or None
    return command_line("report", scenes, {"o": out_dir, **options})


# ======================================================================
#  The scene page
# ======================================================================

class _Pictures:
    """Writes a scene page's PNGs into the staging folder; returns their page-relative src."""

    def __init__(self, staging: Path, exposure: im.Exposure) -> None:
        self.folder = staging / "images"
        self.exposure = exposure

    def radiance(self, name: str, rgb: np.ndarray) -> str:
        im.write_png(self.folder / f"{name}.png", im.srgb8(rgb, self.exposure))
        return f"images/{name}.png"

    def false_colour(self, name: str, values: np.ndarray, scale: im.ColourScale) -> str:
        im.write_png(self.folder / f"{name}.png", scale.to_rgba8(values))
        return f"images/{name}.png"


def _scene_context(comparison: Comparison, staging: Path) -> dict:
    """Write the scene's pictures into ``staging`` and return the template's context."""
    m = comparison.metrics
    local, global_ = comparison.images["local"], comparison.images["global"]
    exposure = im.exposure_for(global_.rgb)
    h, w = global_.rgb.shape[:2]
    pictures = _Pictures(staging, exposure)
    # FLIP and CIEDE2000 once: the comparison's own evaluation when it kept it.
    pair = getattr(comparison, "pair", None) or mx.ImagePair(local.rgb, global_.rgb)
    de_mean, de_p95, de_map = pair.delta_e2000
    signed_y = im.luminance(comparison.terms.error)
    ladder = _ladder_pictures(comparison, staging, pictures)
    im_src = {t: pictures.radiance(t, comparison.images[t].rgb) for t in comparison.images}
    terms, term_scale = _term_pictures(comparison, pictures)
    _write_text(staging / "images" / "histogram.svg", im.error_histogram_svg(
        signed_y, de_map, de_mean=de_mean, de_p95=de_p95))
    return {
        "m": _metric_function(m), "metrics": m, "name": comparison.scene.name,
        "description": _scene_description(comparison), "validation": _validation(m),
        "exposure": exposure, "width": w, "height": h, "src": im_src,
        "differences": _difference_pictures(comparison, pair, pictures),
        "terms": terms, "term_scale": term_scale,
        "phong": _phong_pictures(local, m.get("form"), pictures),
        "ladder": ladder,
        "shadings": _shading_pictures(ladder),
        "histogram": "images/histogram.svg", "files": _file_list(m),
        "materials": getattr(comparison.scene, "materials", "original"),
        "metric_rows": _metric_rows(), "formulas": mx.FORMULAS,
        "version": __version__,
    }


def _difference_pictures(comparison: Comparison, pair: mx.ImagePair,
                         pictures: _Pictures) -> list[dict]:
    """local | global difference maps: |E|, signed Y(E), HDR-FLIP, CIEDE2000."""
    error = comparison.terms.error
    abs_map = np.abs(error).mean(axis=2)
    signed_y = im.luminance(error)
    limit = im.signed_limit([signed_y])
    de_map = pair.delta_e2000[2]
    maps = (
        ("abs", "|local \u2212 global|", abs_map, im.ColourScale(
            im.MAGNITUDE_CMAP, 0.0, im.magnitude_limit(abs_map),
            f"mean over R, G, B of |local \u2212 global|, linear radiance; 0 to the "
            f"{im.SIGNED_PERCENTILE:g}th percentile")),
        ("signed", "Y(local \u2212 global)", signed_y, im.ColourScale(
            im.DIVERGING_CMAP, -limit, limit,
            f"luminance of local \u2212 global; symmetric \u00b1 the "
            f"{im.SIGNED_PERCENTILE:g}th percentile of |Y|; red: local too bright")),
        ("flip", "HDR-FLIP", pair.flip[1], im.ColourScale(
            im.MAGNITUDE_CMAP, 0.0, 1.0, "HDR-FLIP per pixel, 0 (no visible difference) to 1")),
        ("de2000", "CIEDE2000", de_map, im.ColourScale(
            im.MAGNITUDE_CMAP, 0.0, im.magnitude_limit(de_map),
            f"CIEDE2000 per pixel; 0 to the {im.SIGNED_PERCENTILE:g}th percentile")),
    )
    return [{"key": key, "label": label, "scale": scale,
             "src": pictures.false_colour(f"diff_{key}", values, scale)}
            for key, label, values, scale in maps]


def _term_pictures(comparison: Comparison,
                   pictures: _Pictures) -> tuple[list[dict], im.ColourScale]:
    """The decomposition row, on one signed scale for all its terms."""
    m = comparison.metrics
    rows = list(TERM_ROWS) + ([MODEL_ROW] if m.get("form", "physical") != "physical" else [])
    term_maps = {key: im.luminance(getattr(comparison.terms, key)) for key, *_ in rows}
    limit = im.signed_limit(list(term_maps.values()))
    scale = im.ColourScale(
        im.DIVERGING_CMAP, -limit, limit,
        f"luminance Y of each term, linear radiance; one symmetric scale \u00b1{limit:.3g} "
        f"for the row: the {im.SIGNED_PERCENTILE:g}th percentile of |Y| over all its terms; "
        "red positive, blue negative, white zero")
    terms = [{"key": key, "title": title, "formula": formula, "note": note, "metric": metric,
              "src": pictures.false_colour(f"term_{key}", term_maps[key], scale)}
             for key, title, formula, note, metric in rows]
    return terms, scale


def _phong_pictures(local: object, form: str | None, pictures: _Pictures) -> list[dict]:
    """The Phong terms of the local render (its AOVs), with their share of it."""
    formulas = PHONG_FORMULAS_CLASSIC if form == "classic" else PHONG_FORMULAS
    total = max(im.luminance(local.rgb).sum(), 1e-30)
    phong = []
    for aov, formula in formulas.items():
        values = local.aovs.get(aov)
        if values is None or (aov == "emission" and not np.any(values)):
            continue
        phong.append({"key": aov, "title": aov, "formula": formula,
                      "share": float(im.luminance(values).sum() / total),
                      "src": pictures.radiance(f"phong_{aov}", values)})
    return phong


def _ladder_pictures(comparison: Comparison, staging: Path, pictures: _Pictures) -> list[dict]:
    """The ladder: a chart and its rungs, at the page's exposure."""
    if not getattr(comparison, "ladder", None):
        return []
    _write_text(staging / "images" / "ladder.svg", im.ladder_svg(comparison.metrics["ladder"]))
    return [{"index": i, "id": rung.id, "label": rung.label,
             "src": pictures.radiance(f"ladder_{rung.id}", rung.image),
             "time_ms": getattr(rung, "time_ms", None)}
            for i, rung in enumerate(comparison.ladder)]


#: The pipeline's three shadings, shown side by side (docs/design.md 3.7).
SHADING_RUNGS = ("raster_flat", "raster_gouraud", "raster_phong")


def _shading_pictures(ladder: list[dict]) -> list[dict]:
    """The flat, Gouraud and Phong frames (their ladder pictures), when they were drawn."""
    by_id = {r["id"]: r for r in ladder}
    return [by_id[r] for r in SHADING_RUNGS if r in by_id]


def _file_list(m: dict) -> list[dict]:
    files = [{"href": href, "key": key, "note": FILE_NOTES.get(key, "")}
             for key, href in m.get("files", {}).items()]
    files.append({"href": "metrics.json", "key": "metrics.json",
                  "note": "every number on this page, with formulas and settings"})
    return files


#: Shown beside a metric of local_vs_global: its value with the renders' noise removed,
#: or its noise floor (docs/design.md 3.8).
NOISE_COMPANIONS = {"relmse": ("relmse_noise_removed", "noise removed"),
                    "rmse": ("rmse_noise_removed", "noise removed"),
                    "mae": ("mae_noise_floor", "noise floor")}


def _metric_rows() -> list[dict]:
    rows = []
    for metric in mx.summary_metrics():
        row = {"label": metric.label, "key": f"local_vs_global.{metric.summary_key}",
               "fmt": metric.fmt, "formula": metric.formula}
        if metric.summary_key in NOISE_COMPANIONS:
            name, label = NOISE_COMPANIONS[metric.summary_key]
            row["beside"] = {"key": f"local_vs_global.{name}", "name": name, "label": label,
                             "formula": mx.FORMULAS.get(name, "")}
        rows.append(row)
    return rows


VALIDATION_TITLES = {
    "local_shadowed_vs_direct": "local_shadowed vs the direct light",
    "light_paths_vs_path": "light_paths vs Mitsuba path",
    "raster_vs_local": "raster (OpenGL) vs pixel-centre local_phong",
}
_STATES = {True: "passed", False: "failed", None: "not applicable"}


def _validation(m: dict) -> dict:
    """The badge: every validation's state, and one for the page (failed if any failed)."""
    checks = []
    for name, v in m["validation"].items():
        state = _STATES[v.get("passed")]
        checks.append({"name": name, "title": VALIDATION_TITLES.get(name, name),
                       "state": state, "css": state.replace(" ", "-"),
                       "method": v.get("method", ""), "note": v.get("note", ""), "values": v})
    states = [c["state"] for c in checks]
    overall = ("failed" if "failed" in states else "passed" if "passed" in states
               else "not applicable")
    return {"state": overall, "css": overall.replace(" ", "-"), "checks": checks}


def _scene_description(comparison: Comparison) -> str:
    try:
        from ..scenes import scene_description

        return scene_description(Path(comparison.scene.path))
    except (ImportError, OSError, UnicodeDecodeError):
        return ""


# ======================================================================
#  Numbers with their metrics.json key
# ======================================================================

def lookup(metrics: dict, key: str) -> object:
    """``metrics["a"]["b"][0]`` for ``key = "a.b.0"``."""
    value: object = metrics
    for part in key.split("."):
        value = value[int(part)] if isinstance(value, list) else value[part]  # type: ignore[index]
    return value


def format_value(value: object, fmt: str = "sig") -> str:
    if value is None:
        return {"db": "\u221e (identical)"}.get(fmt, "\u2013")
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        v = float(value)
        if fmt in ("pct", "pct2"):
            text = f"{100 * v:.{1 if fmt == 'pct' else 2}f}"
            return text.lstrip("-") if float(text) == 0 else text  # no "-0.0 %"
        if fmt == "db":
            return f"{v:.2f}"
        if fmt == "time":
            return f"{v:.2f}"
        if fmt == "int":
            return f"{int(v)}"
        if fmt == "fix3":
            return f"{v:.3f}"
        if fmt == "sig4":
            return f"{v:.4g}"
        return f"{v:.3g}"
    return str(value)


def standard_error_of(metrics: dict, key: str) -> float | None:
    """The standard error metrics.json holds for ``key``: the parallel ``*_se`` key of
    one of its parts (``a.b_se``, ``a.per_bounce_se.0``, ``a.per_lobe_se.direct.diffuse``),
    or None."""
    parts = key.split(".")
    for i in range(len(parts) - 1, -1, -1):
        if parts[i].isdigit():
            continue
        try:
            value = lookup(metrics, ".".join([*parts[:i], parts[i] + "_se", *parts[i + 1:]]))
        except (KeyError, IndexError, TypeError, ValueError):
            continue
        return float(value) if isinstance(value, (int, float)) else None
    return None


def format_error(se: float, fmt: str) -> str:
    """``se`` in the unit and with the decimals of a value formatted with ``fmt`` (at
    least one significant digit): "0.1" beside "47.2" (pct)."""
    scale = 100 if fmt in ("pct", "pct2") else 1
    shown = se * scale
    if fmt in ("pct", "pct2"):
        decimals = 1 if fmt == "pct" else 2
        if 0 < shown < 10 ** -decimals:
            return f"{shown:.1g}"
        return f"{shown:.{decimals}f}"
    return f"{shown:.2g}"


def _metric_function(m: dict, prefix: str = "") -> Callable[..., Markup]:
    """m(key, fmt) -> <span data-metric=key data-value=json>formatted</span>, followed by
    <span class="se"> ± its standard error</span> where metrics.json has one."""

    def metric(key: str, fmt: str = "sig", unit: str = "") -> Markup:
        value = lookup(m, key)
        text = format_value(value, fmt)
        unit_attr = Markup(' data-unit="%"') if fmt in ("pct", "pct2") else Markup("")
        suffix = escape(unit) if unit else (Markup("\u202f%") if fmt in ("pct", "pct2") else "")
        html = Markup('<span class="num" data-metric="{}" data-value="{}"{}>{}{}</span>').format(
            prefix + key, json.dumps(value), unit_attr, text, suffix)
        se = standard_error_of(m, key) if value is not None else None
        if se is not None:
            html += Markup('<span class="se" data-se="{}" title="standard error"> ± {}</span>'
                           ).format(json.dumps(se), format_error(se, fmt))
        return html

    return metric


# ======================================================================
#  Files
# ======================================================================

def _render(template: str, context: dict) -> str:
    return _environment().get_template(template).render(**context)


@functools.cache
def _environment() -> jinja2.Environment:
    """The pages' Jinja environment, made once per process: it keeps the compiled
    templates (compiling them took ~0.23 s of every page)."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                             autoescape=jinja2.select_autoescape(["html"]),
                             trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    env.filters["fmt"] = format_value
    env.globals["css"] = Markup(CSS.read_text(encoding="utf-8"))
    return env


def _write_text(path: Path, text: str) -> None:
    atomic_write(path, text)


def _staging(out: Path):  # noqa: ANN202 - a context manager yielding the staging folder
    """Write into a staging folder inside ``out``, moved into place (index.html last)."""
    return staged_folder(out, label="report")


def unique_names(bases: Sequence[str]) -> list[str]:
    """Folder names (of pages, of sweep points): each base, or ``base-2``, ``base-3``...
    when it repeats."""
    names: list[str] = []
    for base in bases:
        name, k = base, 2
        while name in names:
            name, k = f"{base}-{k}", k + 1
        names.append(name)
    return names


def _scene_names(comparisons: Sequence[Comparison]) -> list[str]:
    return [c.scene.name or "scene" for c in comparisons]
