"""``pk.render(scene, "raster", ...)``: one frame as a :class:`phongkit.rendering.Image`."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import PhongkitError
from ..rendering import Image
from .geometry import DEFAULT_TESSELLATION, Geometry
from .pipeline import DEFAULT_SHADOW_MAP, SHADINGS, Frame, Rasteriser

#: The raster technique's options and their defaults.
DEFAULTS = {"shading": "phong", "shadows": False, "tessellation": DEFAULT_TESSELLATION,
            "shadow_map": DEFAULT_SHADOW_MAP, "shader": None, "validate": True}
#: Largest tessellation and shadow-map size accepted (memory, GL limits).
MAX_TESSELLATION = 4096
MAX_SHADOW_MAP = 2730  # 6 faces side by side within a 16384-texel texture


@dataclass
class RasterImage(Image):
    """A raster frame as an :class:`~phongkit.rendering.Image`, with what drew it: the frame's
    targets (position, ids), the triangles and the validation report."""

    frame: Frame | None = field(default=None, repr=False)
    geometry: Geometry | None = field(default=None, repr=False)
    validation: dict = field(default_factory=dict)


def check_options(shading: object, shadows: object, tessellation: object,
                  shadow_map: object) -> tuple[str, bool, int, int]:
    from ..arguments import _integer

    if shading not in SHADINGS:
        raise PhongkitError(f"shading must be one of {', '.join(SHADINGS)}, got {shading!r}")
    if not isinstance(shadows, bool):
        raise PhongkitError(f"shadows must be True or False, got {shadows!r}")
    tessellation = _integer(tessellation, "tessellation")
    if not 3 <= tessellation <= MAX_TESSELLATION:
        raise PhongkitError(f"tessellation must be 3 to {MAX_TESSELLATION} segments around a "
                            f"sphere, got {tessellation}")
    shadow_map = _integer(shadow_map, "shadow_map")
    if not 16 <= shadow_map <= MAX_SHADOW_MAP:
        raise PhongkitError(f"shadow_map must be 16 to {MAX_SHADOW_MAP} texels a side, got "
                            f"{shadow_map}")
    return shading, shadows, tessellation, shadow_map


def read_shader(shader: str | os.PathLike) -> str:
    """A user's fragment shader file (phongkit prepends #version and its interface)."""
    path = Path(shader)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise PhongkitError(f"cannot read shader {path}: {e}; give a GLSL fragment shader "
                            "file") from None
    # phongkit writes the #version line itself (before its interface).
    return "\n".join("" if line.strip().startswith("#version") else line
                     for line in text.splitlines()) + "\n"


def frame_image(scene: object, frame: Frame, rasteriser: Rasteriser, shading: str,
                shadows: bool, shader: str | None) -> RasterImage:
    """The frame as the local technique's image: rgb, the AOVs, provenance."""
    import mitsuba as mi

    from .context import renderer_string
    from .pipeline import AOV_TARGETS

    extra = {"raster_renderer": renderer_string(), "raster_shading": shading,
             "raster_shadows": int(shadows), "raster_tessellation": rasteriser.tessellation,
             "raster_shadow_map": rasteriser.shadow_map if shadows else 0,
             "raster_frame_ms": round(frame.draw_ms, 3),
             "raster_readback_ms": round(frame.read_ms, 3),
             "raster_shadow_map_ms": round(frame.shadow_ms, 3),
             "raster_area_lights": "point"}
    if shader is not None:
        extra["raster_shader"] = str(shader)
    return RasterImage(rgb=frame.rgb("image"), technique="raster", spp=1, seed=0,
                 variant=mi.variant(), scene_name=scene.name, scene_hash=scene.content_hash,
                 # a user's shader writes the image only
                 aovs={} if shader is not None else {name: frame.rgb(name)
                                                      for name in AOV_TARGETS},
                 time_s=(frame.draw_ms + frame.shadow_ms) / 1000, extra=extra,
                       frame=frame, geometry=rasteriser.geometry)


def render_raster(scene: object, *, shading: str = "phong", shadows: bool = False,
                  tessellation: int = DEFAULT_TESSELLATION,
                  shadow_map: int = DEFAULT_SHADOW_MAP,
                  shader: str | os.PathLike | None = None, validate: bool = True,
                  repeats: int = 1, rasteriser: Rasteriser | None = None,
                  references: dict | None = None) -> RasterImage:
    """Draw ``scene`` with OpenGL and validate it against a pixel-centre local_phong.

    Parameters
    ----------
    scene
        A scene from :func:`phongkit.load_scene`.
    shading
        ``flat``, ``gouraud`` or ``phong`` (:data:`SHADINGS`).
    shadows
        Shadows from shadow maps.
    tessellation
        Segments around a sphere.
    shadow_map
        The shadow maps' texels a side.
    shader
        A user's fragment shader file (see shaders/user_interface.glsl) drawn in place
        of phongkit's model; the validation then grades it (``raster_validation`` in the
        image's metadata, :func:`phongkit.raster.user_shader.check_shader` for a
        verdict).
    validate
        Validate the frame against the pixel-centre local_phong render.
    repeats
        Draw the frame that many times and keep the fastest time.
    rasteriser, references
        ``rasteriser`` (the scene already on the GPU, at this tessellation and map size)
        and ``references`` (the pixel-centre renders by shadows, filled in) let several
        frames of one scene share both.

    Returns
    -------
    RasterImage
        The frame, with its validation report.

    Raises
    ------
    PhongkitError
        A bad option or an unreadable shader file.
    """
    from .validation import validate_frame

    shading, shadows, tessellation, shadow_map = check_options(shading, shadows,
                                                               tessellation, shadow_map)
    fragment = None if shader is None else read_shader(shader)
    if rasteriser is None:
        rasteriser = Rasteriser(scene, tessellation=tessellation, shadow_map=shadow_map)
    frame = rasteriser.draw(shading, shadows, fragment, repeats=repeats)
    if fragment is not None:  # the ids and positions come from phongkit's own shader
        own = rasteriser.draw(shading, shadows)
        for name in ("position", "ids"):
            frame.targets[name] = own.targets[name]
    image = frame_image(scene, frame, rasteriser, shading, shadows, shader)
    if validate:
        report = validate_frame(scene, frame, rasteriser, shading, shadows, references)
        image.validation = report
        image.extra["raster_validation"] = json.dumps(report, sort_keys=True)
    return image


def render_technique(scene: object, technique: object, *, spp: int, seed: int,
                     light: int | None, options: dict) -> RasterImage:
    """The technique registry's entry point (``renderer``): ``options`` are the raster
    options (:data:`DEFAULTS`); ``spp`` and ``seed`` do not apply (one deterministic
    frame, the model at each fragment).

    Parameters
    ----------
    scene
        A scene from :func:`phongkit.load_scene`.
    technique
        The technique's registry entry.
    spp, seed, light
        The registry's common arguments; not used by the raster frame.
    options
        Keywords of :func:`render_raster` (:data:`DEFAULTS`, and ``repeats``).

    Returns
    -------
    RasterImage
        The validated frame.

    Raises
    ------
    PhongkitError
        An option that is not a raster option, or a bad value of one.
    """
    unknown = sorted(set(options) - set(DEFAULTS) - {"repeats"})
    if unknown:
        raise PhongkitError(f"{', '.join(unknown)}: not an option of technique 'raster'; "
                            f"its options are {', '.join(DEFAULTS)}")
    return render_raster(scene, **options)


def ladder_frames(scene: object, rungs: dict[str, dict]) -> dict[str, RasterImage]:
    """One validated frame per ladder rung (rung -> its raster options), all drawn from
    one upload of the scene, the pixel-centre references shared."""
    rasteriser = Rasteriser(scene)
    references: dict = {}
    return {rung: render_raster(scene, **options, rasteriser=rasteriser,
                                references=references)
            for rung, options in rungs.items()}
