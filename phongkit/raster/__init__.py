"""The pipeline model: the loaded scene rasterised with OpenGL shaders (docs/design.md 3.7).

    img = pk.render(scene, "raster", shading="phong", shadows=True, tessellation=64)

Every polygon is shaded on its own by GLSL shaders (``shaders/*.glsl``): ``flat`` (one
colour per face, the model at its centroid with its face normal), ``gouraud`` (the model
per vertex, colours interpolated) or ``phong`` (normals interpolated, the model per
fragment); shadows come from shadow maps. The output has the local technique's layout
(``ambient``, ``diffuse``, ``specular``, ``emission`` AOVs) and every run is validated
against a pixel-centre ``local_phong`` render (:mod:`phongkit.raster.validation`).

Nothing here imports moderngl or creates a GL context until a frame is drawn
(:func:`phongkit.raster.context.gl_context`).
"""

from __future__ import annotations

from .frontend import DEFAULTS, RasterImage, render_raster, render_technique
from .pipeline import DEFAULT_SHADOW_MAP, SHADINGS

__all__ = ["DEFAULTS", "DEFAULT_SHADOW_MAP", "SHADINGS", "RasterImage", "render_raster",
           "render_technique"]
