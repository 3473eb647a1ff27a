"""Rendering a scene with one of the techniques of the comparison."""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import mitsuba as mi
import numpy as np

from . import arguments, backend, techniques
from .errors import PhongkitError
from .plugins import AOV_TERMS
from .scenes import Scene, check_scene, clean_mitsuba_error

#: name -> Technique: what renders each (the registry, docs/design.md 3.3, 3.5).
TECHNIQUES = techniques.TECHNIQUES
#: The film formats phongkit reads: its images are linear RGB.
FILM_CHANNELS = {"rgb": ("R", "G", "B"), "rgba": ("R", "G", "B", "A")}


@dataclass
class Image:
    """A rendered image: linear RGB float32 (H, W, 3), its AOVs and provenance.

    Parameters
    ----------
    rgb
        Linear RGB, float32, (H, W, 3).
    technique
        The technique that rendered it.
    spp
        Samples per pixel.
    seed
        The sampler's seed.
    variant
        The Mitsuba variant it was rendered in.
    scene_name
        The scene's name.
    scene_hash
        The scene's ``content_hash``.
    aovs
        The integrator's AOVs by name, (H, W, C) each.
    time_s
        The render's wall time in seconds.
    variance
        The per-pixel-channel variance of ``rgb`` as an estimate of the pixel's mean,
        when the render measured it (second moments; see :func:`moment_variance`).
    extra
        Further provenance for the EXR header (str, int or float values).
    """

    rgb: np.ndarray
    technique: str
    spp: int
    seed: int
    variant: str
    scene_name: str = ""
    scene_hash: str = ""
    aovs: dict[str, np.ndarray] = field(default_factory=dict)
    time_s: float = 0.0
    variance: np.ndarray | None = None
    #: further provenance for the EXR header (str, int or float values)
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def resolution(self) -> tuple[int, int]:
        return int(self.rgb.shape[1]), int(self.rgb.shape[0])

    @property
    def metadata(self) -> dict[str, object]:
        """What the EXR header records about how this image was made."""
        return {"technique": self.technique, "spp": self.spp, "seed": self.seed,
                "variant": self.variant, "scene": self.scene_name,
                "scene_hash": self.scene_hash, "render_time_s": round(self.time_s, 4),
                **self.extra}

    def save(self, path: str | Path) -> Path:
        """Write an EXR (float32, lossless, AOVs and variance as layers, provenance)."""
        from .exr import write_exr

        aovs = dict(self.aovs)
        if self.variance is not None:
            aovs["variance"] = self.variance
        return write_exr(path, self.rgb, aovs=aovs, attributes=self.metadata)


# ----------------------------------------------------------------------
#  Which integrator renders a technique
# ----------------------------------------------------------------------

def integrator_dict(scene: Scene, technique: str, light: int | None = None,
                    options: Mapping[str, object] | None = None) -> dict:
    """The integrator that renders ``technique`` on ``scene``, as a load_dict mapping.

    What each technique is: :data:`phongkit.techniques.TECHNIQUES`.

    Parameters
    ----------
    scene
        A loaded scene.
    technique
        A technique's name.
    light
        Restricts a local technique to one emitter (its index in the scene).
    options
        Further properties of the integrator (e.g. ``{"aovs": "terms, ka"}`` for
        local_phong, ``{"channels": "none"}`` for light_paths, ``{"max_depth": 2}`` for
        path).

    Returns
    -------
    dict
        A mapping for ``mi.load_dict``.

    Raises
    ------
    PhongkitError
        An unknown technique, or ``light`` given for a technique that is not local.
    """
    entry = techniques.get(technique)
    _check_light_restriction(entry, light)
    # -t global renders the scene's own <integrator type="light_paths"> if it has one:
    # its settings, under the caller's options (compare's reference overrides them all).
    own = scene.global_config if technique == "global" else {}
    config = entry.integrator_dict(scene.local_config, {**own, **dict(options or {})})
    return config if light is None else {**config, "light": light}


def _check_light_restriction(entry: techniques.Technique, light: int | None) -> None:
    if light is not None and not entry.local:
        raise PhongkitError(f"only the local techniques can be restricted to one light, "
                            f"not {entry.name!r}")


# ----------------------------------------------------------------------
#  Rendering
# ----------------------------------------------------------------------

def render(scene: Scene, technique: str = "local", *, spp: int | None = None,
           seed: int = 0, light: int | None = None,
           options: Mapping[str, object] | None = None, pixel_centre: bool = False,
           moments: bool = False, **technique_options: object) -> Image:
    """Render ``scene`` with ``technique`` (one Dr.Jit kernel launch).

    Parameters
    ----------
    scene
        A scene from :func:`phongkit.load_scene`.
    technique
        A technique's name (:data:`phongkit.techniques.TECHNIQUES`).
    spp
        Samples per pixel (default: the scene's).
    seed
        The sampler's seed.
    light
        Render a local technique with only that emitter (index in the scene).
    options
        Further integrator properties (see :func:`integrator_dict`).
    pixel_centre
        One sample at the centre of every pixel (deterministic; what the raster
        technique is checked against).
    moments
        Wrap the technique's integrator in phongkit's ``rgb_moments`` integrator, so that
        a Mitsuba integrator without second moments of its own comes back with its
        ``variance`` too.
    **technique_options
        The options of a technique rendered by a Python function, as keywords
        (``pk.render(scene, "raster", shading="gouraud")``), added to ``options``.

    Returns
    -------
    Image
        The render. Renders that write second moments (light_paths, local_phong with
        the ``moments`` AOVs) come back with their ``variance``. Its ``spp`` is what the
        film averaged: a sampler that rounds the count (orthogonal turns 64 into 121)
        renders more than asked for.

    Raises
    ------
    PhongkitError
        Not a loaded scene, a scene loaded in another variant, an unknown technique or
        option, a bad ``spp``, ``seed`` or ``light``, or a render over the budget.

    Notes
    -----
    Thread-safe: renders of one scene from several threads run one after the other
    (Mitsuba aborts the process, or hangs, when one scene is rendered from two threads
    at once, its own ``path`` integrator too); renders of different scenes are not held.
    """
    backend.ensure_ready()
    check_scene(scene, "render")
    if scene.variant != mi.variant():
        raise PhongkitError(f"scene was loaded in variant {scene.variant} but "
                            f"{mi.variant()} is active; load it again after switching")
    light = arguments.check_light(light, len(scene.mi_scene.emitters()))
    entry = techniques.get(technique)
    spp = scene.spp if spp is None else arguments.check_spp(spp)
    seed = arguments.check_seed(seed)
    if entry.renderer is not None:  # a technique rendered by a Python function
        _check_light_restriction(entry, light)
        return entry.render_function()(scene, entry, spp=spp, seed=seed, light=light,
                                       options={**dict(options or {}), **technique_options})
    if technique_options:
        raise PhongkitError(f"{', '.join(sorted(technique_options))}: not an option of "
                            f"technique {technique!r} (its integrator's properties go in "
                            "options={...})")
    config = integrator_dict(scene, technique, light, options)
    if moments:
        config = {"type": "rgb_moments", "nested": config}
    sensor = scene.mi_sensor
    if pixel_centre:
        sensor, spp = pixel_centre_sensor(scene), 1
    if entry.needs_jit:
        require_jit_variant(f"the {technique} technique")

    try:
        integrator = mi.load_dict(config)
    except (RuntimeError, ValueError) as e:  # a property the integrator rejects
        message = re.sub(r'^(At|While loading) dictionary node "root": (failed to '
                         r'instantiate unknown plugin of type "\w+": )?', "",
                         clean_mitsuba_error(e))
        raise PhongkitError(f"rendering {technique}: {message}; check the options given") \
            from None
    arguments.check_render_budget(scene.resolution, spp,
                                 channels=3 + len(integrator.aov_names()),
                                 what=f"rendering {technique}")
    with _scene_lock(scene.mi_scene):
        start = time.perf_counter()
        tensor = mi.render(scene.mi_scene, integrator=integrator, spp=spp, seed=seed,
                           sensor=sensor)
        # what the film averaged: stratified, multijitter, orthogonal and ldsampler round
        # the count up (orthogonal: 64 -> 121), and the variances divide by it
        spp = int(sensor.sampler().sample_count())
        backend.after_render()
        pixels = np.asarray(tensor, dtype=np.float32)
        elapsed = time.perf_counter() - start

    names = film_channel_names(sensor.film(), returned_aovs(integrator))
    rgb, aovs = split_channels(pixels, names)
    m2 = aovs.get("m2.image", aovs.get("m2"))
    variance = None if m2 is None or spp < 2 else moment_variance(rgb, m2, spp)
    return Image(rgb=rgb, technique=technique, spp=spp, seed=seed, variant=mi.variant(),
                 scene_name=scene.name, scene_hash=scene.content_hash, aovs=aovs,
                 time_s=elapsed, variance=variance)


#: The techniques a ``local`` render also writes as local_phong ``passes``: technique ->
#: pass.
LOCAL_PASSES = {"local_shadowed": "shadowed", "local_ao": "occluded"}


def render_local_passes(scene: Scene, *, spp: int, seed: int, aovs: str,
                        ao_samples: int) -> dict[str, Image]:
    """``local``, ``local_shadowed`` and ``local_ao`` from one render (local_phong's
    ``passes``): the camera ray, the light samples and the BSDF are evaluated once for the
    three (0.76 s against 0.43 + 0.50 + 0.73 s for the Cornell box, one thread).

    Each image is the one :func:`render` gives for its technique at ``spp`` and ``seed``,
    bit for bit on a box-filtered film: ``local`` with ``aovs``, ``local_shadowed`` with the
    same groups but ``ka`` (its ``ambient`` is 0), ``local_ao`` with ``ao_samples`` AO rays
    per sample, the terms and ``ao``. (A scene whose own local_phong has
    ``ambient_occlusion`` on renders its local image with ``ao_samples`` rays too.)
    """
    local = render(scene, "local", spp=spp, seed=seed,
                   options={"aovs": aovs, "passes": ",".join(LOCAL_PASSES.values()),
                            "ao_samples": ao_samples})
    layers = local.aovs
    own = {name: layer for name, layer in layers.items()
           if name.split(".")[0] not in LOCAL_PASSES.values()}
    # local_shadowed: local's groups but ka, from the shadowed pass; no ambient, the same
    # emission
    no_ambient = {"ambient": np.zeros_like(own["ambient"])} if "ambient" in own else {}
    shadowed = {name: layers.get(f"shadowed.{name}", no_ambient.get(name, layer))
                for name, layer in own.items() if name != "ka"}
    # local_ao: the terms (its ambient is ka Ia AO, the others local_shadowed's) and ao
    occluded = {name: layers.get(f"occluded.{name}", shadowed[name])
                for name in AOV_TERMS if name in own}
    occluded["ao"] = layers["occluded.ao"]
    images = {"local": replace(local, aovs=own)}
    for technique, rgb, pass_aovs in (("local_shadowed", layers["shadowed"], shadowed),
                                      ("local_ao", layers["occluded"], occluded)):
        m2 = pass_aovs.get("m2")
        images[technique] = replace(
            local, technique=technique, rgb=rgb, aovs=pass_aovs,
            variance=None if m2 is None or local.spp < 2 else moment_variance(rgb, m2, local.spp),
            extra={**local.extra, "rendered_as": "a pass of the local render (local_phong "
                                                  "passes): render_time_s is that render's"})
    return images


def pixel_centre_sensor(scene: Scene) -> mi.Sensor:
    """The scene's camera with one sample at the centre of every pixel: a stratified
    sampler without jitter at 1 spp puts every 1D and 2D sample at 0.5, and a box filter
    gives each sample to its own pixel only."""
    sensor = scene.mi_sensor
    params = mi.traverse(sensor)
    width, height = scene.resolution
    common = {
        "to_world": mi.ScalarTransform4f(
            np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)),
        "near_clip": float(params["near_clip"]), "far_clip": float(params["far_clip"]),
        "film": {"type": "hdrfilm", "width": width, "height": height,
                 "pixel_format": "rgb", "rfilter": {"type": "box"}},
        "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
    }
    kind = str(sensor).split("[", 1)[0]
    if kind == "PerspectiveCamera":
        x_fov = float(np.ravel(params["x_fov"])[0])
        return mi.load_dict({"type": "perspective", "fov": x_fov, "fov_axis": "x",
                             **{k: float(np.ravel(params[k])[0]) for k in
                                ("principal_point_offset_x", "principal_point_offset_y")},
                             **common})
    if kind == "OrthographicCamera":
        return mi.load_dict({"type": "orthographic", **common})
    raise PhongkitError(f"a pixel-centre render needs a perspective or orthographic camera; "
                        f"the scene's sensor is a {kind}")


#: A lock per loaded scene (by the mi.Scene's id; mi.Scene takes no weak references): an
#: id reused after a scene is freed shares its lock, which costs nothing but a wait.
_SCENE_LOCKS: dict[int, threading.Lock] = {}
_SCENE_LOCKS_GUARD = threading.Lock()


def _scene_lock(mi_scene: mi.Scene) -> threading.Lock:
    """The lock that keeps two threads from rendering ``mi_scene`` at once."""
    with _SCENE_LOCKS_GUARD:
        return _SCENE_LOCKS.setdefault(id(mi_scene), threading.Lock())


def require_jit_variant(what: str) -> None:
    """light_paths runs as a Dr.Jit loop; scalar variants would run it in Python."""
    if mi.variant().startswith("scalar"):
        raise PhongkitError(f"{what} renders with light_paths, which needs a JIT variant "
                            f"({mi.variant()} is active): use --variant llvm_ad_rgb (or "
                            "cuda_ad_rgb); in scalar variants render -t path instead")


def returned_aovs(integrator: mi.Integrator) -> list[str]:
    """The AOV channels ``mi.render`` returns after the film's own: the film's AOVs, or
    for light_paths every channel (it derives some from the others)."""
    output_names = getattr(integrator, "output_names", None)
    return output_names() if output_names else integrator.aov_names()


def film_channel_names(film: mi.Film, aov_names: list[str]) -> list[str]:
    """The names of the channels ``mi.render`` returns: the film's, then the AOVs."""
    match = re.search(r"pixel_format\s*=\s*(\w+)", str(film))
    pixel_format = match.group(1) if match else "rgb"
    if pixel_format not in FILM_CHANNELS:
        raise PhongkitError(f"the film's pixel_format is {pixel_format!r}; phongkit compares "
                            f"RGB images: set <string name=\"pixel_format\" value=\"rgb\"/> "
                            f"(or rgba) in the scene's film")
    return [*FILM_CHANNELS[pixel_format], *aov_names]


def split_channels(pixels: np.ndarray, names: list[str]
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Film output (H, W, C) -> (RGB image, {layer: (H, W, 3)}), by channel name.

    ``layer.R``, ``layer.G``, ``layer.B`` become one layer (a view into ``pixels``, not a
    copy, when the three are consecutive, as films write them); the film's alpha and the
    zero ``pad.*`` channels are dropped.
    """
    if pixels.shape[-1] != len(names):
        raise PhongkitError(f"the film returned {pixels.shape[-1]} channels for "
                            f"{len(names)} names; is the scene's film an hdrfilm?")
    index = {name: i for i, name in enumerate(names)}

    def layer(prefix: str) -> np.ndarray:
        first = index[prefix + "R"]
        if [index.get(prefix + c) for c in "GB"] == [first + 1, first + 2]:
            return pixels[..., first:first + 3]  # a view: no copy
        return pixels[..., [index[prefix + c] for c in "RGB"]]

    rgb = layer("")
    layers = dict.fromkeys(name.rsplit(".", 1)[0] for name in names
                           if "." in name and not name.startswith("pad."))
    return rgb, {name: layer(name + ".") for name in layers}


def moment_variance(mean: np.ndarray, m2: np.ndarray, spp: int) -> np.ndarray:
    """Variance of a pixel mean of ``spp`` independent samples from their moments:
    (m2 - mean^2) / (spp - 1), in float64 and clamped at 0 (rounding can go below).

    Parameters
    ----------
    mean
        The samples' mean per pixel channel.
    m2
        The samples' second moment (mean of the squares) per pixel channel.
    spp
        The number of samples; needs spp >= 2: one sample says nothing about its
        variance.

    Returns
    -------
    numpy.ndarray
        The variance, float32, shaped like ``mean``.

    Raises
    ------
    PhongkitError
        ``spp < 2``.
    """
    if spp < 2:
        raise PhongkitError(f"a variance needs at least 2 samples per pixel, got {spp}")
    mean64 = np.asarray(mean, dtype=np.float64)
    var = (np.asarray(m2, dtype=np.float64) - mean64 * mean64) / (spp - 1)
    return np.maximum(var, 0.0).astype(np.float32)


def combine(images: list[Image]) -> Image:
    """Independent renders of one technique (other seeds) -> one render of all their
    samples: rgb and every AOV (second moments included) averaged with weights spp.

    Parameters
    ----------
    images
        Renders of one technique of one scene, with the same AOVs.

    Returns
    -------
    Image
        One image of ``sum(spp)`` samples, with the first image's seed and their total
        render time.
    """
    total = sum(img.spp for img in images)

    def mean(arrays: list[np.ndarray]) -> np.ndarray:
        weighted = sum(np.asarray(a, dtype=np.float64) * img.spp
                       for a, img in zip(arrays, images))
        return (weighted / total).astype(np.float32)

    first = images[0]
    rgb = mean([img.rgb for img in images])
    aovs = {name: mean([img.aovs[name] for img in images]) for name in first.aovs}
    m2 = aovs.get("m2.image", aovs.get("m2"))
    return Image(rgb=rgb, technique=first.technique, spp=total, seed=first.seed,
                 variant=first.variant, scene_name=first.scene_name,
                 scene_hash=first.scene_hash, aovs=aovs,
                 time_s=sum(img.time_s for img in images),
                 variance=None if m2 is None or total < 2 else moment_variance(rgb, m2, total))
