"""Local vs global: render the four techniques, decompose, validate, measure.

``compare`` renders ``local`` and ``local_shadowed`` with the same seeds (so the
shadow term is exact), the path-traced ``direct`` and ``global`` references in
independent passes (so every image has a per-pixel variance), checks
``local_shadowed`` against Mitsuba's ``direct`` and computes the terms and
metrics of DESIGN.md 3.3/3.4.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__, metrics
from .cache import PhongkitWarning, ReferenceCache
from .decompose import Terms, best_ambient, decompose, fractions
from .errors import PhongkitError
from .exr import write_exr
from .render import Image, combine_passes, render, render_passes
from .scenes import Scene, check_spp

#: progress(stage, done, total): called as work advances; the CLI draws it.
Progress = Callable[[str, int, int], None]

#: Independent passes per image: their spread is the per-pixel variance (passes - 1 dof).
DEFAULT_PASSES = 8
DEFAULT_GLOBAL_SPP_FACTOR = 16
MAX_GLOBAL_SPP = 65536
#: Scenes with up to this many lights get the shadow term split per light.
MAX_LIGHTS_SPLIT = 8
#: Seed offsets keep the path-traced passes independent of the local ones.
SEED_OFFSETS = {"local": 0, "local_shadowed": 0, "direct": 1_000_003, "global": 2_000_029}
FORMULAS = {
    "relmse": "mean((x - r)^2 / (r^2 + eps)), eps = 1e-2",
    "mae": "mean(|x - r|)",
    "rmse": "sqrt(mean((x - r)^2))",
    "psnr_db": "10 log10(1 / mean((srgb(x) - srgb(r))^2)), images clamped to [0, 1]",
    "flip": "HDR-FLIP mean, exposures pinned to [-3, 4] stops",
    "delta_e2000": "CIEDE2000 of linear sRGB -> XYZ -> Lab (D65), both scaled by 1/P99(Y_ref)",
    "z_test": "|a - b| / sqrt(var_a + var_b), two-sided Student-t with passes - 1 dof "
              "(variances estimated from the passes), alpha 0.01 with Sidak correction, "
              "passes if >= 99.75 % of pixel-channels pass",
    "global_mrse": "mean over pixels of sd(Y) / max(Y, 1e-3) of the global reference",
    "fractions": "sum of luminance Y (Rec. 709) of the term / sum Y(global)",
}


def _silent(stage: str, done: int, total: int) -> None:
    pass


@dataclass
class Comparison:
    """The four images, their variances, the terms and the metrics of one scene."""

    scene: Scene
    images: dict[str, Image]
    variances: dict[str, np.ndarray]
    terms: Terms
    metrics: dict
    files: dict[str, str] = field(default_factory=dict)

    @property
    def validation_passed(self) -> bool | None:
        return self.metrics["validation"]["local_shadowed_vs_direct"]["passed"]

    def save(self, directory: str | os.PathLike) -> Path:
        """Write the EXRs, terms/*.exr and metrics.json into ``directory``.

        Everything is written into a temporary folder beside it first and then
        moved into place, so an interrupted save leaves no half-written file.
        """
        out = Path(directory)
        check_output_folder(out)
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".phongkit-", dir=out))
        try:
            for technique, image in self.images.items():
                aovs = dict(image.aovs)
                if technique in self.variances:
                    aovs["variance"] = self.variances[technique]
                write_exr(staging / f"{technique}.exr", image.rgb, aovs=aovs,
                          attributes=image.metadata)
                self.files[technique] = f"{technique}.exr"
            for name, term in self.terms.as_dict().items():
                write_exr(staging / "terms" / f"{name}.exr", term.astype(np.float32),
                          attributes={"term": name, "scene": self.scene.name,
                                      "scene_hash": self.scene.content_hash})
                self.files[f"terms/{name}"] = f"terms/{name}.exr"
            self.metrics["files"] = dict(self.files)
            (staging / "metrics.json").write_text(json.dumps(self.metrics, indent=2) + "\n")
            for path in sorted(staging.rglob("*")):
                if path.is_file():
                    target = out / path.relative_to(staging)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(path, target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return out


def check_output_folder(out: Path) -> None:
    """Fail before any work if nothing can be written into ``out``."""
    existing = out
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK):
        raise PhongkitError(f"cannot write into {out}: {existing} is not a writable folder; "
                            "choose another output folder with -o")


# ----------------------------------------------------------------------
#  Rendering the references
# ----------------------------------------------------------------------

def _reference(scene: Scene, technique: str, *, spp_per_pass: int, passes: int, seed: int,
               cache: ReferenceCache | None, progress: Progress,
               noise: float | None = None, max_spp: int = MAX_GLOBAL_SPP
               ) -> tuple[Image, np.ndarray]:
    """A path-traced reference and the variance of its mean, from the cache if possible.

    With ``noise``, passes are added until the mean relative standard error of
    the image is at most ``noise`` (or ``max_spp`` is reached).
    """
    key = None
    if cache is not None:
        key = cache.key(scene=scene.content_hash, technique=technique, spp=spp_per_pass,
                        passes=passes, noise=noise, max_spp=max_spp, seed=seed,
                        resolution=scene.resolution, variant=scene.variant,
                        rfilter=scene.rfilter)
        hit = cache.load(key, resolution=scene.resolution)
        if hit is not None:
            rgb, variance, attributes = hit.rgb, hit.aovs["variance"], hit.attributes
            progress(f"{technique} (cached)", 1, 1)
            return Image(rgb=rgb, technique=technique, spp=int(attributes.get("spp", 0)),
                         seed=seed, variant=scene.variant, scene_name=scene.name,
                         scene_hash=scene.content_hash), variance

    images: list[Image] = []
    total = passes
    while True:
        images.append(render(scene, technique, spp=spp_per_pass, seed=seed + len(images)))
        mean, variance = (combine_passes(images) if len(images) >= 2
                          else (images[0], np.zeros_like(images[0].rgb)))
        if noise is None:
            progress(technique, len(images), total)
            if len(images) >= passes:
                break
            continue
        achieved = (metrics.mean_relative_standard_error(mean.rgb, variance)
                    if len(images) >= 2 else math.inf)
        progress(f"{technique} (noise {achieved:.4f} -> {noise})", len(images),
                 max(len(images) + 1, 2))
        if len(images) >= 2 and achieved <= noise:
            break
        if (len(images) + 1) * spp_per_pass > max_spp:
            warnings.warn(f"{technique}: stopped at {len(images) * spp_per_pass} spp (the cap) "
                          f"with relative standard error {achieved:.4f} > {noise}",
                          PhongkitWarning, stacklevel=2)
            break
    if cache is not None and key is not None:
        cache.store(key, mean.rgb, {"variance": variance}, mean.metadata)
    return mean, variance


# ----------------------------------------------------------------------
#  The comparison
# ----------------------------------------------------------------------

def compare(scene: Scene, *, spp: int | None = None, global_spp: int | None = None,
            noise: float | None = None, seed: int = 0, passes: int = DEFAULT_PASSES,
            max_global_spp: int = MAX_GLOBAL_SPP, cache: ReferenceCache | None = None,
            progress: Progress | None = None) -> Comparison:
    """Render local, local_shadowed, direct and global; decompose and measure.

    ``spp`` is the local renders' sample count (default: the scene's),
    ``global_spp`` the references' (default 16x spp, at most 65536), or ``noise``
    the mean relative standard error the global reference must reach. Each is
    rendered in ``passes`` independent passes for a per-pixel variance.
    """
    progress = progress or _silent
    spp = scene.spp if spp is None else check_spp(spp)
    if global_spp is not None and noise is not None:
        raise PhongkitError("give either global_spp or noise, not both")
    if global_spp is not None:
        check_spp(global_spp, "global_spp")
    if noise is not None and not (isinstance(noise, (int, float)) and 0 < noise < 1):
        raise PhongkitError(f"noise must be a relative standard error in (0, 1), got {noise!r}"
                            "; e.g. --noise 0.02 for 2 %")
    if isinstance(passes, bool) or not isinstance(passes, int) or passes < 2:
        raise PhongkitError(f"passes must be an integer >= 2, got {passes!r}")
    if not scene.mi_scene.emitters():
        raise PhongkitError(f"scene {scene.name} has no lights: there is nothing to compare; "
                            "add an emitter")
    form = scene.local_config.get("form", "physical")

    local_pass = max(1, spp // passes)
    global_total = global_spp or min(DEFAULT_GLOBAL_SPP_FACTOR * spp, max_global_spp)
    global_pass = max(1, global_total // passes)
    timings: dict[str, float] = {}

    # ---------------- local and local_shadowed, with the same seeds ----------------
    images: dict[str, Image] = {}
    variances: dict[str, np.ndarray] = {}
    for technique in ("local", "local_shadowed"):
        start = time.perf_counter()
        images[technique], variances[technique] = render_passes(
            scene, technique, spp=local_pass, passes=passes, seed=seed)
        timings[technique] = time.perf_counter() - start
        progress(technique, 1, 1)

    # ---------------- the path-traced references ----------------
    for technique in ("global", "direct"):
        start = time.perf_counter()
        images[technique], variances[technique] = _reference(
            scene, technique, spp_per_pass=global_pass, passes=passes,
            seed=seed + SEED_OFFSETS[technique], cache=cache, progress=progress,
            noise=noise if technique == "global" else None, max_spp=max_global_spp)
        timings[technique] = time.perf_counter() - start

    local, shadowed = images["local"], images["local_shadowed"]
    direct, global_ = images["direct"], images["global"]

    # ---------------- validation: local_shadowed vs Mitsuba direct ----------------
    start = time.perf_counter()
    validation = _validate(scene, form, shadowed, direct, variances, local_pass, seed, passes,
                           cache)
    timings["validation"] = time.perf_counter() - start
    if validation["passed"] is False:
        warnings.warn(f"{scene.name}: validation failed: local_shadowed does not agree with "
                      f"Mitsuba's direct ({validation['method']}, relMSE "
                      f"{validation['relmse']:.3g})", PhongkitWarning, stacklevel=2)

    # ---------------- terms, summaries, metrics ----------------
    start = time.perf_counter()
    terms = decompose(local.rgb, local.aovs["ambient"], shadowed.rgb, direct.rgb, global_.rgb)
    fit = best_ambient(local.rgb, local.aovs["ambient"], local.aovs["ka"], global_.rgb)
    report = {
        "scene": scene.name,
        "scene_path": str(scene.path),
        "scene_hash": scene.content_hash,
        "variant": scene.variant,
        "form": form,
        "rfilter": scene.rfilter,
        "resolution": list(scene.resolution),
        "spp": {"local": local.spp, "global": global_.spp, "direct": direct.spp},
        "passes": passes,
        "seed": seed,
        "lights": len(scene.mi_scene.emitters()),
        "validation": {"local_shadowed_vs_direct": validation},
        "local_vs_global": metrics.summary(local.rgb, global_.rgb),
        "decomposition": fractions(terms, local.rgb, global_.rgb),
        "best_ambient": fit.Ia,
        "best_ambient_fit": {"relmse_before": fit.relmse_before,
                             "relmse_after": fit.relmse_after, "rmse_before": fit.rmse_before,
                             "rmse_after": fit.rmse_after, "clamped": fit.clamped,
                             "ambient_used": list(scene.local_config.get(
                                 "ambient", {}).get("value", [0.0, 0.0, 0.0]))},
        "noise": {
            "global_mrse": metrics.mean_relative_standard_error(global_.rgb,
                                                                variances["global"]),
            "direct_mrse": metrics.mean_relative_standard_error(direct.rgb,
                                                                variances["direct"]),
            "target": noise,
        },
        "formulas": FORMULAS,
        "versions": _versions(),
    }
    if 1 < len(scene.mi_scene.emitters()) <= MAX_LIGHTS_SPLIT:
        start_lights = time.perf_counter()
        report["decomposition"]["per_light"] = _per_light(scene, global_, local_pass, passes, seed)
        timings["per_light"] = time.perf_counter() - start_lights
    timings["metrics"] = time.perf_counter() - start
    report["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    if cache is not None:
        report["cache"] = {"dir": str(cache.root), "hits": cache.hits, "misses": cache.misses}
    return Comparison(scene=scene, images=images, variances=variances, terms=terms,
                      metrics=report)


def _validate(scene: Scene, form: str, shadowed: Image, direct: Image,
              variances: dict[str, np.ndarray], local_pass: int, seed: int,
              passes: int, cache: ReferenceCache | None) -> dict:
    """local_shadowed vs direct: bitwise for one delta light, else a per-pixel z-test."""
    relmse = metrics.relmse(shadowed.rgb, direct.rgb)
    if form != "physical":
        return {"applicable": False, "passed": None, "relmse": relmse, "method": "none",
                "note": f"validation applies to the physical form only; the {form} form "
                        "differs from the physical BRDF by design (see the model term)"}
    if scene.has_single_delta_light and not scene.variant.startswith("scalar"):
        # Deterministic per camera ray: the same seed gives the same pixels as `path`
        # (in the JIT variants; scalar ones hand out camera samples differently).
        ours = render(scene, "local_shadowed", spp=local_pass, seed=seed)
        theirs, _ = _reference(scene, "direct", spp_per_pass=local_pass, passes=1, seed=seed,
                               cache=cache, progress=_silent)
        difference = np.abs(ours.rgb - theirs.rgb)
        scale = np.maximum(np.abs(theirs.rgb), 1e-6)
        return {"applicable": True, "method": "bitwise (one delta light, same seed)",
                "passed": bool((difference <= 1e-6 * scale).all()),
                "relmse": relmse, "relmse_same_seed": metrics.relmse(ours.rgb, theirs.rgb),
                "max_abs_diff": float(difference.max()),
                "identical_pixels": float((difference == 0).mean())}
    # Both variances come from `passes` independent passes: a t-test, not a z-test.
    z = metrics.z_test(shadowed.rgb, direct.rgb, variances["local_shadowed"],
                       variances["direct"], dof=passes - 1)
    return {"applicable": True, "method": f"per-pixel t-test ({passes - 1} dof)",
            "passed": bool(z.passed),
            "relmse": relmse, "fraction_passed": z.fraction_passed, "p_min": z.p_min,
            "significance": z.significance}


def _per_light(scene: Scene, global_: Image, spp: int, passes: int, seed: int) -> list[dict]:
    """Each light's direct share and the part of it the local model leaks through shadows.

    S_l = (local_l - A) - local_shadowed_l, rendered with light l alone and the passes
    and seeds of the full local renders, so that sum_l S_l = S for delta lights.
    """
    total = float(metrics.luminance(global_.rgb).sum()) or float("nan")
    rows = []
    for index, emitter in enumerate(scene.mi_scene.emitters()):
        local_l, _ = render_passes(scene, "local", spp=spp, passes=passes, seed=seed,
                                   light=index)
        shadowed_l, _ = render_passes(scene, "local_shadowed", spp=spp, passes=passes,
                                      seed=seed, light=index)
        leak = (local_l.rgb - local_l.aovs["ambient"]) - shadowed_l.rgb
        rows.append({
            "light": emitter.id() or f"#{index}",
            "index": index,
            "direct_fraction": float(metrics.luminance(shadowed_l.rgb).sum()) / total,
            "shadow_leak_fraction": float(metrics.luminance(leak).sum()) / total,
        })
    return rows


def _versions() -> dict[str, str]:
    import drjit
    import mitsuba

    return {"phongkit": __version__, "mitsuba": mitsuba.__version__, "drjit": drjit.__version__}


__all__ = ["Comparison", "compare", "PhongkitWarning"]
