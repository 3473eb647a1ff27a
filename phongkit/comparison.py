"""Local vs global: render, decompose, validate, measure.

``compare`` renders ``local`` and ``local_shadowed`` with the same seed (so the shadow
term is exact) and the path-traced reference once, with ``light_paths``: its image is
``global``, its emission + k = 1 channels are ``direct``, its k >= 2 channels the
interreflection R, split by bounce, lobe and light, and its per-sample second moments
give every variance (spp - 1 degrees of freedom). Two validations run on every
comparison: ``local_shadowed`` against ``direct`` (the local model against Mitsuba's
path tracer: bitwise for one delta light, a per-pixel z-test otherwise) and
``light_paths`` against Mitsuba's own ``path`` at the same seed on a 1-spp render
(bitwise; with a cache, run when the reference is rendered and stored with it:
:func:`reference`); both are in :mod:`phongkit.validation`. Then the terms and metrics of
docs/design.md 3.3-3.5.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import mitsuba as mi
import numpy as np

from . import __version__, arguments, files, metrics
from .cache import PhongkitWarning, ReferenceCache, this_run
from .decompose import (
    TERM_NAMES,
    UNDEFINED_REASON,
    Parent,
    StandardErrors,
    Terms,
    best_ambient,
    decompose,
    fractions,
    path_fractions,
    per_light,
)
from .errors import PhongkitError
from .exr import write_exr
from .ladder import Rung, fit_ambients, measure, rung_ids, rungs
from .plugins import light_group_keys
from .progress import Progress, silent
from .rendering import (
    Image,
    combine,
    moment_variance,
    render,
    render_local_passes,
    require_jit_variant,
)
from .scenes import Scene
from .techniques import TECHNIQUES
from .validation import validate_light_paths, validate_local

DEFAULT_GLOBAL_SPP_FACTOR = 16
MAX_GLOBAL_SPP = 65536
#: The global reference's seeds start here, clear of the local renders' seed.
GLOBAL_SEED_OFFSET = 1_000_003
#: The reference is rendered in chunks of about this many samples (progress, and
#: Dr.Jit's 2^32-lane limit); each chunk is one kernel launch with its own seed. Each
#: launch costs ~0.4 s at 256x256 beyond its samples (measured): 2^26 samples (~18 s
#: here) keep that under 3 %.
CHUNK_SAMPLES = 1 << 26
#: Part of every cache key: raised whenever the reference's numbers change for the same
#: inputs (2: light_paths derives the channels that follow from others).
REFERENCE_RECIPE = 2
#: light_paths' settings for the reference: bounce channels and lights with their own.
BOUNCES = 4
LIGHT_GROUPS = 8
#: light_paths' settings that the reference fixes, whatever the scene's own
#: ``<integrator type="light_paths">`` says, and why (hide_emitters: the local renders').
REFERENCE_SETTINGS = {
    "max_depth": (-1, "the reference is the full rendering equation"),
    "rr_depth": (5, "Mitsuba path's default, which the light_paths vs path check uses"),
    "channels": ("all", "the decomposition needs every channel"),
    "bounces": (BOUNCES, "the decomposition's bounce channels"),
    "light_groups": (LIGHT_GROUPS, "the per-light numbers' channels"),
    "hide_emitters": (None, "the same as the local renders' (local_phong's hide_emitters)"),
}
#: The AOVs of compare's local render (local_shadowed's: the same but ka).
LOCAL_AOVS = "terms, ka, lights, moments"
#: The ambient-occlusion rung traces at least this many AO rays per pixel (spread over
#: its samples), so that its noise does not decide its error.
AO_RAYS_PER_PIXEL = 64
#: The formula of every number metrics.json holds (one table, in phongkit.metrics).
FORMULAS = metrics.FORMULAS


@dataclass
class Comparison:
    """The images (with their variances), the terms, the ladder and the metrics of one scene.

    Made by :func:`compare`.

    Parameters
    ----------
    scene
        The scene compared.
    images
        The renders by technique (``local``, ``local_shadowed``, ``global``, ...).
    terms
        The decomposition's terms.
    metrics
        The numbers of metrics.json (:meth:`to_json`).
    ladder
        The ladder's rungs.
    pair
        Local against global with its HDR-FLIP and CIEDE2000 maps, evaluated once for
        metrics.json and reused by the report.
    files
        What :meth:`save` wrote: image name -> its path relative to the folder.
    """

    scene: Scene
    images: dict[str, Image]
    terms: Terms
    metrics: dict
    ladder: list[Rung] = field(default_factory=list)
    pair: metrics.ImagePair | None = None
    files: dict[str, str] = field(default_factory=dict)

    @property
    def validation_passed(self) -> bool | None:
        """False if either validation failed, True if one passed and none failed
        (metrics.json's ``validation_passed``, :func:`validation_verdict`)."""
        return validation_verdict(self.metrics["validation"])

    def save(self, directory: str | os.PathLike) -> Path:
        """Write the EXRs, terms/*.exr, ladder/*.exr and metrics.json into ``directory``.

        Everything is written into a staging folder inside it first and moved into place
        when complete (metrics.json last), so an interrupted save leaves no half-written
        file; every destination is checked before the first render is written.

        Parameters
        ----------
        directory
            The folder to write into.

        Returns
        -------
        Path
            ``directory``.

        Raises
        ------
        PhongkitError
            A destination cannot be written (checked before anything is).
        """
        out = Path(directory)
        files.check_output_tree(out, output_files(BOUNCES))
        with files.staged_folder(out, label="save") as staging:
            for technique, image in self.images.items():
                file = TECHNIQUES[technique].file
                if file is not None:
                    image.save(staging / file)  # its layers and variance too
                    self.files[technique] = file
            provenance = {"scene": self.scene.name, "scene_hash": self.scene.content_hash}
            for name, term in self.terms.as_dict().items():
                write_exr(staging / "terms" / f"{name}.exr", term.astype(np.float32),
                          attributes={"term": name, **provenance})
                self.files[f"terms/{name}"] = f"terms/{name}.exr"
            for rung in self.ladder:
                write_exr(staging / "ladder" / f"{rung.id}.exr", rung.image.astype(np.float32),
                          attributes={"rung": rung.id, "label": rung.label, **provenance})
                self.files[f"ladder/{rung.id}"] = f"ladder/{rung.id}.exr"
            self.metrics["files"] = dict(self.files)
            files.atomic_write(staging / "metrics.json", self.to_json())
        return out

    def to_json(self) -> str:
        """metrics.json's text (see :func:`metrics_json`).

        Returns
        -------
        str
            Strict JSON, an undefined number null with its reason.
        """
        return metrics_json(self.metrics)


def metrics_json(tree: object) -> str:
    """The text of metrics.json, of one comparison's metrics or a list of them: strict
    JSON, an undefined number null with its reason."""
    return metrics.to_json(tree, {"decomposition": UNDEFINED_REASON})


def validation_verdict(validation: dict) -> bool | None:
    """THE verdict of a comparison's validations (metrics.json's ``validation``): False
    if any failed, True if one passed and none failed, None if none applied. compare,
    report and sweep all exit on it."""
    states = [check.get("passed") for check in validation.values()]
    if False in states:
        return False
    return True if True in states else None


def output_files(bounces: int = BOUNCES) -> list[str]:
    """Every file :meth:`Comparison.save` writes, relative to its folder: what the CLI
    checks before the first render (the renders' files are the technique registry's).

    Parameters
    ----------
    bounces
        The number of interreflection bounces the ladder has rungs for.

    Returns
    -------
    list[str]
        Paths relative to the comparison's folder, metrics.json last.
    """
    return ([t.file for t in TECHNIQUES.values() if t.file is not None]
            + [f"terms/{name}.exr" for name in TERM_NAMES]
            + [f"ladder/{rung}.exr" for rung in rung_ids(bounces)] + ["metrics.json"])


# ----------------------------------------------------------------------
#  The path-traced reference
# ----------------------------------------------------------------------

def _chunks(total: int, pixels: int) -> list[int]:
    """spp per kernel launch: ``total`` split into chunks of about CHUNK_SAMPLES."""
    per_chunk = max(1, CHUNK_SAMPLES // max(pixels, 1))
    sizes = [per_chunk] * (total // per_chunk)
    return sizes + ([total % per_chunk] if total % per_chunk else [])


def render_reference(scene: Scene, *, spp: int | None = None, noise: float | None = None,
                     seed: int = GLOBAL_SEED_OFFSET, max_spp: int = MAX_GLOBAL_SPP,
                     cache: ReferenceCache | None = None,
                     progress: Progress = silent) -> Image:
    """The global reference: light_paths with all its channels, from the cache if possible.

    Exactly ``spp`` samples per pixel, or with ``noise`` as many as it takes for the
    mean relative standard error of the image to reach ``noise`` (at most ``max_spp``).
    Rendered in chunks (one kernel launch each, seeds ``seed``, ``seed + 1``, ...) whose
    means and second moments are combined.

    Parameters
    ----------
    scene
        A loaded scene.
    spp
        Exactly this many samples per pixel.
    noise
        The mean relative standard error the image must reach.
    seed
        The first chunk's seed.
    max_spp
        The most samples per pixel ``noise`` may take.
    cache
        A reference cache to read the image from, or store it in.
    progress
        Called as the chunks are rendered (:mod:`phongkit.progress`).

    Returns
    -------
    Image
        The reference, with its ``variance``.
    """
    return reference(scene, spp=spp, noise=noise, seed=seed, max_spp=max_spp, cache=cache,
                     progress=progress)[0]


def reference_key(scene: Scene, *, spp: int | None, noise: float | None, seed: int,
                  max_spp: int) -> dict:
    """What the reference depends on (the cache key's parts): the scene without its
    integrator (:attr:`Scene.reference_hash`), the sensor, and the reference's recipe.
    Nothing of the local model's settings."""
    return {"scene": scene.reference_hash, "sensor": scene.sensor, "technique": "global",
            "spp": spp, "noise": noise, "max_spp": max_spp if noise else None, "seed": seed,
            "resolution": scene.resolution, "variant": scene.variant,
            "rfilter": scene.rfilter, "chunk": CHUNK_SAMPLES, "recipe": REFERENCE_RECIPE,
            **reference_options(scene)}


def reference_arguments(spp: int, global_spp: int | None, noise: float | None, seed: int,
                        max_global_spp: int = MAX_GLOBAL_SPP) -> dict:
    """The keywords of :func:`reference` (its spp, noise, seed, max_spp) that
    :func:`compare` passes for its ``spp`` (the local renders'), ``global_spp``,
    ``noise`` and ``seed``: a sweep renders the same reference ahead of its points."""
    if global_spp is None and noise is None:
        global_spp = min(DEFAULT_GLOBAL_SPP_FACTOR * spp, max_global_spp)
    return {"spp": global_spp, "noise": noise, "seed": seed + GLOBAL_SEED_OFFSET,
            "max_spp": max_global_spp}


#: The EXR header attribute of a cache entry that holds its light_paths vs path check.
CHECK_ATTRIBUTE = "light_paths_vs_path"


def reference(scene: Scene, *, spp: int | None = None, noise: float | None = None,
              seed: int = GLOBAL_SEED_OFFSET, max_spp: int = MAX_GLOBAL_SPP,
              cache: ReferenceCache | None = None, progress: Progress = silent
              ) -> tuple[Image, dict, dict | None]:
    """:func:`render_reference`, with where the image came from and its check.

    Returns ``(image, provenance, check)``: ``provenance`` is ``{"cached": bool, "key":
    ..., "made_by": {run, command, host, pid, time}}`` (metrics.json's ``reference``);
    ``check`` the light_paths vs path validation of the integrator that rendered it
    (:func:`~phongkit.validation.validate_light_paths` at its seed and settings, which
    the cache key holds): run once when a cache entry is rendered and stored with it, so
    that every comparison reading the entry reads its check too; None without a cache
    (the caller runs it) or from an entry stored without one.

    With a cache, the key is claimed while it is looked up and rendered: another
    process that needs the same reference at the same time waits, then reads it.
    """
    options = reference_options(scene)
    if cache is None:
        return (_render_reference(scene, spp, noise, seed, max_spp, options, progress),
                {"cached": False, "key": None, "made_by": this_run()}, None)
    key = cache.key(**reference_key(scene, spp=spp, noise=noise, seed=seed, max_spp=max_spp))
    with cache.claim(key, waiting=lambda: progress("global (waiting: another run renders "
                                                   "this reference)", 0, 1)):
        hit = cache.load(key, resolution=scene.resolution)
        if hit is not None:
            progress("global (cached)", 1, 1)
            return (_image_from_cache(hit, scene, seed),
                    {"cached": True, "key": key, "made_by": cache.made_by(hit)},
                    _stored_check(hit))
        image = _render_reference(scene, spp, noise, seed, max_spp, options, progress)
        check = _light_paths_check(scene, seed, options)
        made_by = cache.made_now()
        cache.store(key, image.rgb, image.aovs,
                    {**image.metadata, CHECK_ATTRIBUTE: json.dumps(check)}, made_by=made_by)
    return image, {"cached": False, "key": key, "made_by": made_by}, check


def _light_paths_check(scene: Scene, seed: int, options: dict) -> dict:
    """The light_paths vs path validation, run now (``cached`` false)."""
    return {**validate_light_paths(scene, seed, options), "cached": False}


def _stored_check(hit) -> dict | None:  # noqa: ANN001 - an ExrImage
    """The light_paths vs path check a cache entry was stored with, marked as read from
    the cache; None for an entry without one."""
    try:
        check = json.loads(str(hit.attributes[CHECK_ATTRIBUTE]))
    except (KeyError, ValueError):
        return None
    return {**check, "cached": True,
            "method": f"{check.get('method', '')}; run when this cached reference was "
                      "rendered (metrics.json reference.made_by)"}


def _render_reference(scene: Scene, spp: int | None, noise: float | None, seed: int,
                      max_spp: int, options: dict, progress: Progress) -> Image:
    pixels = scene.resolution[0] * scene.resolution[1]
    chunks: list[Image] = []

    def render_chunk(chunk_spp: int) -> Image:
        chunks.append(render(scene, "global", spp=chunk_spp, seed=seed + len(chunks),
                             options=options))
        return combine(chunks) if len(chunks) > 1 else chunks[0]

    if noise is not None:
        return _render_to_noise(render_chunk, noise, max_spp, pixels, progress)
    sizes = _chunks(spp, pixels)
    for i, size in enumerate(sizes):
        progress("global", i, len(sizes))
        image = render_chunk(size)
    progress("global", len(sizes), len(sizes))
    return image


def _render_to_noise(render_chunk: Callable[[int], Image], noise: float, max_spp: int,
                     pixels: int, progress: Progress) -> Image:
    """Add chunks until the mean relative standard error is at most ``noise``: it falls
    like 1/sqrt(spp), so each step renders what the last estimate says is missing."""
    per_chunk = max(2, CHUNK_SAMPLES // max(pixels, 1))
    image = render_chunk(min(16, max_spp))
    while True:
        check_moments(image)
        achieved = metrics.mean_relative_standard_error(image.rgb, image.variance)
        progress(f"global (noise {achieved:.4f} -> {noise})",
                 min(image.spp, max_spp), max_spp)
        if achieved <= noise:
            return image
        if image.spp >= max_spp:
            warnings.warn(f"global: stopped at {image.spp} spp (the cap) with relative "
                          f"standard error {achieved:.4f} > {noise}", PhongkitWarning,
                          stacklevel=3)
            return image
        needed = math.ceil(image.spp * (achieved / noise) ** 2 * 1.05) - image.spp
        image = render_chunk(max(1, min(needed, per_chunk, max_spp - image.spp)))


def _image_from_cache(hit, scene: Scene, seed: int) -> Image:  # noqa: ANN001 - an ExrImage
    aovs = {k: v for k, v in hit.aovs.items() if k != "variance" and v.ndim == 3}
    spp = int(hit.attributes.get("spp", 0))
    m2 = aovs.get("m2.image")
    return Image(rgb=hit.rgb, technique="global", spp=spp, seed=seed, variant=scene.variant,
                 scene_name=scene.name, scene_hash=scene.content_hash, aovs=aovs,
                 variance=None if m2 is None or spp < 2 else moment_variance(hit.rgb, m2, spp))


def reference_options(scene: Scene) -> dict:
    """light_paths' settings for the reference (and its check against path): every
    setting of :data:`REFERENCE_SETTINGS`, so none of the scene's own applies."""
    hide = bool(scene.local_config.get("hide_emitters", False))
    return {key: hide if value is None else value
            for key, (value, _) in REFERENCE_SETTINGS.items()}


def integrator_overrides(scene: Scene) -> dict:
    """The settings of the scene's ``<integrator type="light_paths">`` that the
    comparison replaces: {setting: {"scene": ..., "used": ..., "why": ...}}."""
    used = reference_options(scene)
    return {key: {"scene": value, "used": used[key], "why": REFERENCE_SETTINGS[key][1]}
            for key, value in scene.global_config.items()
            if key in used and value != used[key]}


def direct_of(global_: Image) -> Image:
    """``direct`` from the global render: emission + the k = 1 channels (as ``path`` at
    max_depth=2 would render it), with its variance from ``m2.direct``."""
    aovs = global_.aovs
    rgb = (aovs["emission"] + aovs["bounce.1"]).astype(np.float32)
    variance = (moment_variance(rgb, aovs["m2.direct"], global_.spp)
                if global_.spp >= 2 else None)
    return Image(rgb=rgb, technique="direct", spp=global_.spp, seed=global_.seed,
                 variant=global_.variant, scene_name=global_.scene_name,
                 scene_hash=global_.scene_hash, time_s=0.0, variance=variance)


def interreflection_of(global_: Image) -> np.ndarray:
    """R: the k >= 2 channels of the global render, summed (float64)."""
    return sum((global_.aovs[f"bounce.{k}"].astype(np.float64)
                for k in range(2, BOUNCES + 1)), np.zeros(global_.rgb.shape))


# ----------------------------------------------------------------------
#  The local side: what a comparison renders without its reference
# ----------------------------------------------------------------------

@dataclass
class LocalSide:
    """``local``, ``local_shadowed`` and ``local_ao`` (one render) and the raster frames
    with their validation, for one scene, spp and seed: the part of a comparison that
    needs no reference. Plain data (it pickles), so that a sweep can render it in one task
    and compare it in another, on another worker.

    Made by :func:`render_local_side`; ``timings`` are its stages' seconds (metrics.json's
    ``timings_s.local`` and ``.raster``).
    """

    renders: dict[str, Image]
    frames: dict[str, Image]
    raster_check: dict
    timings: dict[str, float]
    scene_hash: str
    spp: int
    seed: int

    def made_for(self, scene: Scene, spp: int, seed: int) -> bool:
        """Whether it was rendered from ``scene`` (by its content hash) at ``spp``, ``seed``."""
        return (self.scene_hash, self.spp, self.seed) == (scene.content_hash, spp, seed)

    def check_for(self, scene: Scene, spp: int, seed: int) -> None:
        """Raise unless it was rendered from ``scene`` at ``spp`` and ``seed``."""
        if not self.made_for(scene, spp, seed):
            made, asked = ((self.scene_hash, self.spp, self.seed),
                           (scene.content_hash, spp, seed))
            raise PhongkitError(
                f"the local renders given were made for scene {made[0][:12]} at {made[1]} "
                f"spp, seed {made[2]}, not {asked[0][:12]} at {asked[1]} spp, seed "
                f"{asked[2]}; render them with render_local_side for this comparison")


def render_local_side(scene: Scene, *, spp: int | None = None, seed: int = 0) -> LocalSide:
    """The local side of :func:`compare` at ``spp`` (default: the scene's) and ``seed``."""
    spp = scene.spp if spp is None else arguments.check_spp(spp)
    seed = arguments.check_seed(seed)
    timings = {}
    start = time.perf_counter()
    renders = render_local_passes(scene, spp=spp, seed=seed, aovs=LOCAL_AOVS,
                                  ao_samples=max(1, -(-AO_RAYS_PER_PIXEL // spp)))
    timings["local"] = time.perf_counter() - start
    start = time.perf_counter()
    frames, raster_check = _raster_frames(scene)
    # (their draw targets and triangles, most of their bytes, are not compared)
    frames = {rung: replace(frame, frame=None, geometry=None) for rung, frame in frames.items()}
    timings["raster"] = time.perf_counter() - start
    return LocalSide(renders=renders, frames=frames, raster_check=raster_check,
                     timings=timings, scene_hash=scene.content_hash, spp=spp, seed=seed)


# ----------------------------------------------------------------------
#  The comparison
# ----------------------------------------------------------------------

def compare(scene: Scene, *, spp: int | None = None, global_spp: int | None = None,
            noise: float | None = None, seed: int = 0, max_global_spp: int = MAX_GLOBAL_SPP,
            cache: ReferenceCache | None = None, progress: Progress | None = None,
            local_side: LocalSide | None = None) -> Comparison:
    """Render local, local_shadowed and the global reference; decompose and measure.

    ``spp`` is the local renders' sample count (default: the scene's), ``global_spp``
    the reference's (default 16x spp, at most 65536), or ``noise`` the mean relative
    standard error the reference must reach. Both are honoured exactly.

    Parameters
    ----------
    scene
        A scene from :func:`phongkit.load_scene`, with at least one light.
    spp
        The local renders' sample count (default: the scene's).
    global_spp
        The reference's sample count (default 16x spp, at most 65536).
    noise
        The mean relative standard error the reference must reach (instead of
        ``global_spp``).
    seed
        The local renders' seed.
    max_global_spp
        The most samples per pixel ``noise`` may take.
    cache
        A reference cache (:class:`phongkit.cache.ReferenceCache`).
    progress
        Called as the work advances (:mod:`phongkit.progress`).
    local_side
        The local renders and raster frames, when :func:`render_local_side` made them
        already (a sweep does, in a task of their own); for this scene, ``spp`` and
        ``seed``.

    Returns
    -------
    Comparison
        The images, terms, ladder and metrics.

    Raises
    ------
    PhongkitError
        Bad sample settings (``global_spp`` and ``noise`` together, ``spp=0``), a bad
        seed or cache, a scene without lights, or a ``local_side`` of another scene or
        settings.
    """
    progress = progress or silent
    require_jit_variant("compare")
    arguments.check_comparison(spp=spp, global_spp=global_spp, noise=noise)
    arguments.check_cache(cache)
    seed = arguments.check_seed(seed)
    spp = scene.spp if spp is None else arguments.check_spp(spp)
    if not scene.mi_scene.emitters():
        raise PhongkitError(f"scene {scene.name} has no lights: there is nothing to compare; "
                            "add an emitter")
    overrides = integrator_overrides(scene)
    if overrides:
        warnings.warn(f"{scene.name}: the comparison overrides the scene's light_paths "
                      "settings " + ", ".join(f"{k}={v['scene']} -> {v['used']} ({v['why']})"
                                             for k, v in overrides.items()),
                      PhongkitWarning, stacklevel=2)
    # ---------------- local, local_shadowed, local_ao and the raster frames ----------
    if local_side is None:
        local_side = render_local_side(scene, spp=spp, seed=seed)
    local_side.check_for(scene, spp, seed)
    timings = dict(local_side.timings)

    def timed(stage: str, work: Callable[[], object]) -> object:
        start = time.perf_counter()
        value = work()
        timings[stage] = time.perf_counter() - start
        return value

    local, shadowed, occluded = (local_side.renders[t]
                                 for t in ("local", "local_shadowed", "local_ao"))
    for technique in local_side.renders:
        progress(technique, 1, 1)

    # ---------------- the path-traced reference, once ----------------
    global_, provenance, reference_check = timed("global", lambda: reference(
        scene, **reference_arguments(spp, global_spp, noise, seed, max_global_spp),
        cache=cache, progress=progress))
    direct = direct_of(global_)
    images = {"local": local, "local_shadowed": shadowed, "local_ao": occluded,
              "direct": direct, "global": global_}
    frames, raster_check = local_side.frames, local_side.raster_check

    for image in images.values():
        check_moments(image)

    # ---------------- the two validations ----------------
    form = scene.local_config.get("form", "physical")
    validation = {
        "local_shadowed_vs_direct": timed("validation", lambda: validate_local(
            scene, form, shadowed, direct, seed, {"aovs": LOCAL_AOVS})),
        "light_paths_vs_path": reference_check or timed(
            "validation_light_paths", lambda: _light_paths_check(
                scene, seed + GLOBAL_SEED_OFFSET, reference_options(scene))),
        "raster_vs_local": raster_check,
    }
    for name, check in validation.items():
        if check["passed"] is False:
            warnings.warn(f"{scene.name}: validation {name} failed ({check['method']})",
                          PhongkitWarning, stacklevel=2)

    # ---------------- terms, summaries, metrics ----------------
    start = time.perf_counter()
    terms = decompose(local.rgb, local.aovs["ambient"], shadowed.rgb, direct.rgb, global_.rgb,
                      interreflection=interreflection_of(global_))
    pair = metrics.ImagePair(local.rgb, global_.rgb)
    numbers = _metrics(scene, form, images, terms, validation, noise, pair)
    timings["metrics"] = time.perf_counter() - start
    ladder = timed("ladder", lambda: _ladder({**images, **frames}, numbers, pair))
    numbers["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    numbers["reference"] = provenance
    if cache is not None:
        numbers["cache"] = {"dir": str(cache.root), "hits": cache.hits, "misses": cache.misses}
    return Comparison(scene=scene, images=images, terms=terms, metrics=numbers, ladder=ladder,
                      pair=pair)


def _metrics(scene: Scene, form: str, images: dict[str, Image], terms: Terms,
             validation: dict, noise: float | None, pair: metrics.ImagePair) -> dict:
    """metrics.json (docs/design.md 4.1) of a finished comparison."""
    local, shadowed, direct, global_ = (images[t] for t in
                                        ("local", "local_shadowed", "direct", "global"))
    fit = best_ambient(local.rgb, local.aovs["ambient"], local.aovs["ka"], global_.rgb)
    emitters = list(scene.mi_scene.emitters())
    keys = light_group_keys(emitters, LIGHT_GROUPS)
    decomposition = decomposition_of(images, terms, keys)
    local_vs_global = pair.summary()
    if local.variance is not None and global_.variance is not None:
        local_vs_global.update(metrics.noise_removed(local.rgb, global_.rgb, local.variance,
                                                     global_.variance))
    if len(emitters) > LIGHT_GROUPS:
        decomposition["per_light_note"] = (
            f"the scene has {len(emitters)} lights: the first {LIGHT_GROUPS} have channels "
            f"of their own, the other {len(emitters) - LIGHT_GROUPS} share 'other'")
    return {
        "scene": scene.name,
        "scene_path": str(scene.path),
        "scene_hash": scene.content_hash,
        "variant": scene.variant,
        "form": form,
        "rfilter": scene.rfilter,
        "scene_parameters": dict(scene.params),
        "sensor": scene.sensor,
        "integrator_overrides": integrator_overrides(scene),
        "materials": {"mode": scene.materials, "kept": scene.materials_kept},
        "resolution": list(scene.resolution),
        "spp": {"local": local.spp, "global": global_.spp},
        "seed": local.seed,
        "lights": len(emitters),
        "light_keys": keys,
        "bounces": BOUNCES,
        "validation": validation,
        "validation_passed": validation_verdict(validation),
        "local_vs_global": local_vs_global,
        "decomposition": decomposition,
        "best_ambient": fit.Ia,
        "best_ambient_fit": {"relmse_before": fit.relmse_before,
                             "relmse_after": fit.relmse_after, "rmse_before": fit.rmse_before,
                             "rmse_after": fit.rmse_after, "clamped": fit.clamped,
                             "ambient_used": list(scene.local_config.get(
                                 "ambient", {}).get("value", [0.0, 0.0, 0.0]))},
        "noise": _noise(global_, direct, noise),
        "formulas": FORMULAS,
        "versions": _versions(),
    }


def decomposition_of(images: dict[str, Image], terms: Terms, keys: list[str]) -> dict:
    """metrics.json's ``decomposition``: every fraction, with its standard error ``*_se``
    (docs/design.md 3.8) where the renders have moments; ``keys``: the light groups."""
    local, shadowed, global_ = (images[t] for t in ("local", "local_shadowed", "global"))
    errors, local_parent, shadowed_parent, se_note = _standard_errors(images, terms)
    decomposition = fractions(terms, local.rgb, global_.rgb, errors, local_parent,
                              shadowed_parent)
    decomposition.update(path_fractions(global_.aovs, global_.rgb, BOUNCES, errors))
    decomposition["per_light"] = per_light(global_.aovs, keys, local.aovs, shadowed.aovs,
                                           global_.rgb, errors, local_parent)
    if se_note:
        decomposition["se_note"] = se_note
    return decomposition


def _standard_errors(images: dict[str, Image], terms: Terms
                     ) -> tuple[StandardErrors | None, Parent | None, Parent | None,
                                str | None]:
    """What the fractions' standard errors come from: light_paths' moments and the local
    renders' (``m2``); ``None`` and why where a render has fewer than 2 spp."""
    local, shadowed, global_ = (images[t] for t in ("local", "local_shadowed", "global"))
    short = [f"{name} ({image.spp} spp)" for name, image in
             (("local", local), ("local_shadowed", shadowed), ("global", global_))
             if image.spp < 2 or not ({"m2", "m2.image"} & set(image.aovs))]
    if short:
        return None, None, None, ("no standard errors: a variance needs at least 2 samples "
                                  f"per pixel with moments; {', '.join(short)}")
    underflowed = [name for name, image in (("local", local), ("local_shadowed", shadowed),
                                            ("global", global_)) if _moments_underflowed(image)]
    if underflowed:
        return None, None, None, (
            f"no standard errors: the per-sample second moments of {', '.join(underflowed)} "
            "underflowed float32 (radiance below ~1e-19: its square is below the smallest "
            "float32); scale every light's intensity up by the same factor, e.g. 1e20")
    errors = StandardErrors(global_.rgb, images["direct"].rgb, terms.interreflection,
                            global_.aovs, global_.spp)
    return (errors, errors.independent(local.rgb, local.aovs["m2"], local.spp),
            errors.independent(shadowed.rgb, shadowed.aovs["m2"], shadowed.spp), None)


def _moments_underflowed(image: Image) -> bool:
    """Whether a pixel of the image's own scale (above 1e-6 of its brightest) has a second
    moment of 0: its square underflowed float32."""
    m2 = image.aovs.get("m2.image", image.aovs.get("m2"))
    if m2 is None:
        return False
    bright = np.abs(image.rgb) > 1e-6 * float(np.abs(image.rgb).max())
    return bool((bright & (m2 == 0)).any())


def check_moments(image: Image) -> None:
    """One line, not a wrong number, where float32 second moments overflowed although
    the render is finite (radiance above ~1.8e19: its square passes 3.4e38)."""
    for name, m2 in image.aovs.items():
        if name.split(".")[0] == "m2" and not np.isfinite(m2).all() \
                and np.isfinite(image.rgb).all():
            peak = float(np.abs(image.rgb).max())
            raise PhongkitError(
                f"{image.technique}: the per-sample second moments ({name}) overflowed "
                f"float32 although the render is finite (radiance up to {peak:.3g}; squares "
                "above 3.4e38): scale every light's intensity down by the same factor, e.g. "
                "1e-20; the fractions do not change")


def _raster_frames(scene: Scene) -> tuple[dict[str, Image], dict]:
    """The pipeline's rungs (phongkit.ladder.RASTER_RUNGS), one OpenGL frame each, and
    their validation against local_phong; none where OpenGL or the scene cannot be
    drawn (the validation says why)."""
    from .ladder import RASTER_RUNGS
    from .raster.context import gl_available

    available, reason = gl_available()
    if not available:
        return {}, {"passed": None, "method": "raster frames vs pixel-centre local_phong",
                    "reason": reason}
    from .raster.frontend import ladder_frames

    try:
        frames = ladder_frames(scene, {rung: options for rung, (_, options)
                                       in RASTER_RUNGS.items()})
    except PhongkitError as e:  # a scene the pipeline cannot draw (an environment light)
        return {}, {"passed": None, "method": "raster frames vs pixel-centre local_phong",
                    "reason": str(e)}
    phong, shadow_map = frames["raster_phong"].validation, frames["raster_shadow_map"].validation
    verdicts = [phong["passed"], shadow_map["shadows"].get("passed")]
    return frames, {
        "passed": False if False in verdicts else (True if True in verdicts else None),
        "renderer": frames["raster_phong"].extra["raster_renderer"],
        "method": "raster frames vs pixel-centre local_phong (Phong shading: interior mesh "
                  "pixels within the tolerance; shadow map vs shadow rays)",
        "phong": phong, "shadow_map": shadow_map["shadows"],
        "frames": {rung: frame.validation for rung, frame in frames.items()
                   if rung not in ("raster_phong", "raster_shadow_map")},
    }


def _ladder(images: dict[str, Image], numbers: dict, pair: metrics.ImagePair) -> list[Rung]:
    """The ladder of docs/design.md 3.6, measured; its rows and fits go into ``numbers`` (what
    metrics.json holds). Its HDR-FLIP scores share ``pair``'s preprocessed global image.
    A rung that is a technique's render (``RungSpec.technique``) is on it when ``images``
    holds that render."""
    local, shadowed, occluded, global_ = (images[t] for t in
                                          ("local", "local_shadowed", "local_ao", "global"))
    ao = occluded.aovs["ao"]
    fits = fit_ambients(shadowed.rgb, local.aovs["ka"], ao, global_.rgb)
    ladder = measure(rungs(local=local.rgb, ambient=local.aovs["ambient"], ka=local.aovs["ka"],
                           shadowed=shadowed.rgb, ambient_occlusion=occluded.rgb, ao=ao,
                           global_=global_.rgb, channels=global_.aovs, bounces=BOUNCES,
                           fits=fits, renders=images), global_.rgb,
                    known_flip={"local": numbers["local_vs_global"]["flip"]},
                    flip_reference=pair.flip_reference)
    numbers["ladder"] = [rung.as_dict() for rung in ladder]
    numbers["ladder_fits"] = {
        name: {"Ia": fit.Ia, "rmse_before": fit.rmse_before, "rmse_after": fit.rmse_after,
               "clamped": fit.clamped}
        for name, fit in (("best_ambient", fits.constant),
                          ("best_ambient_occlusion", fits.occlusion))}
    numbers["best_ambient_occlusion"] = fits.occlusion.Ia
    return ladder


def _noise(global_: Image, direct: Image, target: float | None) -> dict:
    def mrse(image: Image) -> float | None:
        if image.variance is None:
            return None
        return metrics.mean_relative_standard_error(image.rgb, image.variance)

    return {"method": f"per-sample second moments of light_paths ({global_.spp} spp, "
                      f"{global_.spp - 1} degrees of freedom): {FORMULAS['variance']}",
            "global_mrse": mrse(global_), "direct_mrse": mrse(direct), "target": target}


def _versions() -> dict[str, str]:
    import drjit

    return {"phongkit": __version__, "mitsuba": mi.__version__, "drjit": drjit.__version__}


__all__ = ["Comparison", "LocalSide", "compare", "reference", "render_local_side",
           "render_reference", "validation_verdict",
           "PhongkitWarning", "UNDEFINED_REASON"]
