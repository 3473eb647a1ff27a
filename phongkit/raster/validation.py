"""Every raster frame checked against ``local_phong`` at the pixel centres (docs/design.md 3.7).

The reference is a 1-spp ``local_phong`` render with the sample at each pixel's centre
(``pk.render(..., pixel_centre=True)``), area lights collapsed to points as the pipeline
does (``area_lights=point``) and shadow rays where the frame has shadow maps.

- **Phong agreement**: the relative error |raster - local| / max(|local|, floor) per
  pixel-channel over *interior* pixels, those whose 3x3 neighbourhood shows one shape and
  one face (silhouettes and polygon edges are where a pixel centre and a rasterised
  fragment may see different surfaces); floor = 1e-3 of the reference's brightest
  channel: pixels darker than that (a spot light's cone edge, where its falloff
  subtracts two nearly equal angles) are held to 1e-7 of the brightest pixel, float32
  rounding on either side. For meshes the ``phong`` shading must
  agree to :data:`PHONG_TOLERANCE`; for tessellated spheres, disks and cylinders the
  error of the stated tessellation is reported (it is the polygons', not a bug), as is
  every error of ``flat`` and ``gouraud`` shading.
- **Shadow flags**: per interior pixel and light that the light would reach unoccluded,
  the shadow map's verdict (lit or not) against the shadow ray's; at least
  :data:`SHADOW_AGREEMENT` of them must agree (they differ at shadow edges, within a
  texel of the map).
"""

from __future__ import annotations

import numpy as np

from .pipeline import Frame, Rasteriser

PHONG_TOLERANCE = 1e-4
SHADOW_AGREEMENT = 0.999
#: Fewest (pixel, light) pairs a 99.9 % agreement is judged on: below it one pixel at a
#: shadow edge is more than 0.1 % (a 64x64 frame), and the share is reported unjudged.
MIN_SHADOW_PAIRS = 10000
#: Relative-error floor, as a fraction of the reference's largest value.
FLOOR_FRACTION = 1e-3


def interior_mask(ids: np.ndarray) -> np.ndarray:
    """(H, W) bool: drawn pixels whose 3x3 neighbourhood has one shape id and one face id
    (the image border is never interior)."""
    shape, face = ids[..., 0], ids[..., 1]
    height, width = shape.shape
    inside = np.zeros((height, width), dtype=bool)
    core = (slice(1, -1), slice(1, -1))
    same = shape[core] > 0
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            window = (slice(1 + dy, height - 1 + dy), slice(1 + dx, width - 1 + dx))
            same &= (shape[window] == shape[core]) & (face[window] == face[core])
    inside[core] = same
    return inside


def relative_error(actual: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(H, W): the largest per-channel |a - r| / max(|r|, floor) of each pixel."""
    floor = max(float(np.abs(reference).max()) * FLOOR_FRACTION, 1e-30)
    error = np.abs(actual.astype(np.float64) - reference) / np.maximum(np.abs(reference), floor)
    return error.max(axis=-1)


def _max_or_none(values: np.ndarray) -> float | None:
    return float(values.max()) if values.size else None


def reference_renders(scene: object, shadows: bool, n_lights: int,
                      cache: dict | None = None) -> tuple:
    """(local_phong as the frame is drawn, the same without shadow rays or None), both at
    the pixel centres with per-light AOVs; ``cache`` keeps them by shadows for the next
    frame of the same scene."""
    from ..rendering import render

    cache = {} if cache is None else cache
    options = {"area_lights": "point", "aovs": "terms,lights",
               "light_groups": max(n_lights, 1)}
    for flag in {shadows, False}:
        if flag not in cache:
            cache[flag] = render(scene, "local", pixel_centre=True,
                                 options={**options, "shadows": flag})
    return cache[shadows], (cache[False] if shadows else None)


def light_reach(image: object, keys: list[str]) -> np.ndarray:
    """(H, W, L) bool: pixels light l adds something to (its per-light AOVs > 0)."""
    return np.stack([(image.aovs[f"diffuse.{k}"] + image.aovs[f"specular.{k}"]).max(-1) > 0
                     for k in keys], axis=-1)


def validate_frame(scene: object, frame: Frame, rasteriser: Rasteriser, shading: str,
                   shadows: bool, references: dict | None = None) -> dict:
    """The frame against local_phong: the report that goes into the image's metadata."""
    from ..plugins import light_keys

    lights = rasteriser.shading.lights
    shadows = shadows and bool(lights)
    drawn, unshadowed = reference_renders(scene, shadows, len(lights), references)
    ids = frame.targets["ids"]
    interior = interior_mask(ids)

    # ---------------- shadow flags against shadow rays ----------------
    keys = light_keys(list(scene.mi_scene.emitters()))
    flags_agree = np.ones(interior.shape, dtype=bool)
    shadow_report: dict = {"checked": False, "reason": "shadows off"}
    if shadows:
        reach = light_reach(unshadowed, keys)                      # would be lit
        ray_lit = light_reach(drawn, keys)                         # lit by shadow rays
        bits = ids[..., 2].astype(np.int64)
        map_lit = np.stack([(bits >> i) & 1 for i in range(len(lights))], -1).astype(bool)
        judged = reach & interior[..., None]
        agree = (map_lit == ray_lit) | ~judged
        flags_agree = agree.all(axis=-1)
        n_judged = int(judged.sum())
        fraction = float((agree & judged).sum() / n_judged) if n_judged else None
        shadow_report = {
            "checked": True, "lit_pixel_lights": n_judged,
            "agreement": fraction, "threshold": SHADOW_AGREEMENT,
            "shadow_map": rasteriser.shadow_map,
            "passed": (fraction >= SHADOW_AGREEMENT if n_judged >= MIN_SHADOW_PAIRS
                       else None),
        }
        if n_judged < MIN_SHADOW_PAIRS:
            shadow_report["reason"] = (f"{n_judged} lit pixels (and lights) are too few to "
                                       f"judge {100 * SHADOW_AGREEMENT:g} % on (at least "
                                       f"{MIN_SHADOW_PAIRS}: render a larger image)")

    # ---------------- the image against local_phong ----------------
    error = relative_error(frame.rgb("image"), drawn.rgb)
    shape_id = ids[..., 0].astype(np.int64)
    tessellated = np.isin(shape_id, rasteriser.geometry.tessellated_ids)
    judged = interior & flags_agree
    mesh_error = _max_or_none(error[judged & ~tessellated])
    tess_error = _max_or_none(error[judged & tessellated])
    report = {
        "reference": "local_phong, 1 sample at each pixel centre, area_lights=point"
                     + (", shadow rays" if shadows else ""),
        "shading": shading, "tessellation": rasteriser.tessellation,
        "interior_pixels": int(judged.sum()),
        "max_rel_error_meshes": mesh_error,
        "max_rel_error_tessellated": tess_error,
        "mean_rel_error_tessellated": (float(error[judged & tessellated].mean())
                                       if tess_error is not None else None),
        "tolerance": PHONG_TOLERANCE,
        "shadows": shadow_report,
    }
    if shading != "phong":
        report["passed"] = None
        report["reason"] = (f"{shading} shading is not the per-pixel model: its error is "
                            "reported, not judged")
    elif mesh_error is None:
        report["passed"] = None
        report["reason"] = "no interior mesh pixel to judge"
    else:
        report["passed"] = mesh_error <= PHONG_TOLERANCE
    if shadow_report.get("passed") is False:
        report["passed"] = False
    return report
