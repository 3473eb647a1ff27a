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

import importlib

#: public name -> the submodule that defines it (imported on first use: importing
#: ``phongkit.raster.context`` to ask whether GL works loads neither Mitsuba nor GL)
_EXPORTS = {"DEFAULTS": "frontend", "RasterImage": "frontend", "render_raster": "frontend",
            "render_technique": "frontend", "DEFAULT_SHADOW_MAP": "pipeline",
            "SHADINGS": "pipeline", "check_shader": "user_shader"}
__all__ = list(_EXPORTS)


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'phongkit.raster' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __name__), name)
