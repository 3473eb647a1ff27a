"""Grading a user's GLSL fragment shader against ``local_phong`` (the course assignment).

    from phongkit.raster.user_shader import check_shader
    check = check_shader(pk.load_scene("cornell_box", res=64), "my_phong.frag")
    assert check.passed, check.verdict

The shader is written against the interface of ``shaders/user_interface.glsl`` (world
position and normal, kd, ks, ka, alpha, the view and light vectors, each light's
irradiance, the ambient intensity; out: linear radiance) and drawn over the scene's
polygons. Its image is compared, with :func:`phongkit.testing.compare_images` (metric
``rel``, idiff's rules and verdicts), on the interior pixels of
:func:`phongkit.raster.validation.interior_mask` with

- ``local_phong`` at the pixel centres on meshes (the model itself), and
- phongkit's own per-fragment shader on tessellated spheres, disks and cylinders (the
  same polygons: local_phong sees the exact surface, and no shader can draw that).

Pixels at silhouettes and polygon edges count as agreeing. The verdict names the common
mistakes it recognises: the missing 1/pi, sRGB output, a dropped max(0, .), a highlight
in the wrong place (r mirrored the wrong way).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import metrics, testing
from ..colorimetry import srgb_encode
from .validation import interior_mask

#: The default tolerance: per pixel-channel |a - r| / (|r| + 0.01) (testing's ``rel``).
SHADER_FAIL = 1e-3


@dataclass
class ShaderCheck:
    """The outcome: ``comparison`` (testing's ImageComparison, with its error map),
    ``verdict`` (lines for people), ``hints`` (mistakes recognised) and ``image``."""

    comparison: testing.ImageComparison
    verdict: str
    hints: list[str]
    image: object

    @property
    def passed(self) -> bool:
        return self.comparison.verdict != "failure"

    @property
    def exit_code(self) -> int:
        """``phongkit diff``'s: 0 pass, 1 warning, 2 failure."""
        return {"ok": 0, "warning": 1, "failure": 2}[self.comparison.verdict]


def _reference(scene: object, shadows: bool, rasteriser: object
               ) -> tuple[np.ndarray, np.ndarray, object]:
    """(reference image, judged mask, phongkit's own frame): local_phong on meshes,
    phongkit's shader on tessellated shapes."""
    from .frontend import render_raster
    from .validation import reference_renders

    own = render_raster(scene, shading="phong", shadows=shadows, validate=False,
                        tessellation=rasteriser.tessellation,
                        shadow_map=rasteriser.shadow_map, rasteriser=rasteriser)
    local, _ = reference_renders(scene, shadows, len(scene.mi_scene.emitters()))
    ids = own.frame.targets["ids"]
    tessellated = np.isin(ids[..., 0].astype(np.int64), own.geometry.tessellated_ids)
    reference = np.where(tessellated[..., None], own.rgb, local.rgb)
    return reference, interior_mask(ids), own


def diagnose(actual: np.ndarray, reference: np.ndarray, judged: np.ndarray,
             terms: dict[str, np.ndarray]) -> list[str]:
    """The mistakes the difference looks like (most telling first). ``terms``: the
    reference's ``diffuse`` and ``specular`` AOVs (phongkit's own frame)."""
    a, r = actual[judged].astype(np.float64), reference[judged].astype(np.float64)
    hints = []
    if not np.isfinite(a).all():
        hints.append("NaN or infinite radiance: pow() of a negative number? A max(0, r.v) "
                     "(or max(0, n.l)) is missing")
    finite = np.isfinite(a).all(axis=-1)
    a, r = a[finite], r[finite]
    if (a < -1e-6).any():
        hints.append("negative radiance: a max(0, n.l) (or max(0, r.v)) is missing, so "
                     "lights behind a surface subtract light")
    if not len(a) or hints:
        return hints
    diffuse, specular = (terms[k][judged][finite].astype(np.float64)
                         for k in ("diffuse", "specular"))
    # ---------------- mistakes that predict the image from the reference ----------------
    predicted = {
        "about pi times too much diffuse light: the diffuse term needs kd / pi (the 1/pi "
        "of the normalised BRDF)": r + (np.pi - 1) * diffuse,
        "the output looks sRGB-encoded: write linear radiance (phongkit encodes for "
        "display itself)": srgb_encode(np.clip(r, 0, None)),
    }
    off = np.abs(a - r).mean()
    hints += [hint for hint, image in predicted.items()
              if np.abs(a - image).mean() < 0.2 * off]
    if not hints:
        highlight = specular.max(axis=-1) > 1e-3 * max(float(specular.max()), 1e-30)
        error = np.abs(a - r).max(axis=-1) / (np.abs(r).max(axis=-1) + metrics.RELMSE_EPS)
        if highlight.any() and error[highlight].mean() > 10 * error[~highlight].mean():
            hints.append("the highlights are wrong where the diffuse light is right: check "
                         "r = 2 (n.l) n - l (reflect(-l, n) in GLSL) and the exponent")
    return hints


def check_shader(scene: object, shader: str | os.PathLike, *, shadows: bool = False,
                 tessellation: int | None = None, shadow_map: int | None = None,
                 fail: float = SHADER_FAIL, failpercent: float = 0.0,
                 output_dir: str | os.PathLike | None = None) -> ShaderCheck:
    """Draw ``scene`` with the user's fragment ``shader`` and grade it against
    local_phong. On failure (and with ``output_dir``) writes actual.exr, reference.exr
    and difference.exr (the error map) as ``phongkit diff -o`` does.

    Parameters
    ----------
    scene
        A scene from :func:`phongkit.load_scene`.
    shader
        The user's GLSL fragment shader file (see shaders/user_interface.glsl).
    shadows
        Draw with shadow maps.
    tessellation, shadow_map
        As in :func:`phongkit.raster.frontend.render_raster` (default: its defaults).
    fail, failpercent
        The ``rel`` metric's thresholds (:func:`phongkit.testing.compare_images`).
    output_dir
        Where the EXRs go: given, they are written whatever the verdict; ``None``, on
        failure only, into a temporary folder.

    Returns
    -------
    ShaderCheck
        The comparison, the verdict's lines, the hints and the image.

    Raises
    ------
    PhongkitError
        A bad option or an unreadable shader file.
    """
    from .frontend import DEFAULTS, check_options, render_raster
    from .pipeline import Rasteriser

    tessellation = DEFAULTS["tessellation"] if tessellation is None else tessellation
    shadow_map = DEFAULTS["shadow_map"] if shadow_map is None else shadow_map
    _, shadows, tessellation, shadow_map = check_options("phong", shadows, tessellation,
                                                         shadow_map)
    rasteriser = Rasteriser(scene, tessellation=tessellation, shadow_map=shadow_map)
    image = render_raster(scene, shading="phong", shadows=shadows, tessellation=tessellation,
                          shadow_map=shadow_map, shader=shader, validate=False,
                          rasteriser=rasteriser)
    reference, judged, own = _reference(scene, shadows, rasteriser)
    # Pixels not judged (silhouettes, polygon edges, the background) agree by definition.
    actual = np.where(judged[..., None], image.rgb, reference).astype(np.float32)
    comparison = testing.compare_images(actual, reference.astype(np.float32), metric="rel",
                                        fail=fail, failpercent=failpercent)
    hints = [] if comparison.verdict == "ok" else diagnose(actual, reference, judged,
                                                             own.aovs)
    if comparison.verdict == "failure" or output_dir is not None:
        testing.write_difference_images(comparison, output_dir)
    head = {"ok": "PASS", "warning": "WARNING", "failure": "FAILURE"}[comparison.verdict]
    lines = [f"{head}: shader {Path(shader).name} vs local_phong on {int(judged.sum())} "
             f"interior pixels (metric rel, fail {fail:g})"]
    if comparison.verdict != "ok":
        lines += [comparison.message()]
    lines += [f"  hint: {hint}" for hint in hints]
    return ShaderCheck(comparison, "\n".join(lines), hints, image)
