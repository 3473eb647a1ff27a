"""Rendering a scene with one of the four techniques of the comparison."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import mitsuba as mi
import numpy as np

from . import backend
from .errors import PhongkitError
from .plugins import AOV_NAMES
from .scenes import Scene, check_spp

#: technique -> what renders it (DESIGN.md 3.3).
TECHNIQUES = {
    "local": "local_phong as the scene configures it, shadows off",
    "local_shadowed": "local_phong with shadow rays, ambient 0",
    "direct": "Mitsuba path, max_depth=2 (direct light only)",
    "global": "Mitsuba path, max_depth=-1 (the rendering equation)",
}


@dataclass
class Image:
    """A rendered image: linear RGB float32 (H, W, 3), its AOVs and provenance."""

    rgb: np.ndarray
    technique: str
    spp: int
    seed: int
    variant: str
    scene_name: str = ""
    scene_hash: str = ""
    aovs: dict[str, np.ndarray] = field(default_factory=dict)
    time_s: float = 0.0

    @property
    def resolution(self) -> tuple[int, int]:
        return int(self.rgb.shape[1]), int(self.rgb.shape[0])

    @property
    def metadata(self) -> dict[str, object]:
        """What the EXR header records about how this image was made."""
        return {"technique": self.technique, "spp": self.spp, "seed": self.seed,
                "variant": self.variant, "scene": self.scene_name,
                "scene_hash": self.scene_hash, "render_time_s": round(self.time_s, 4)}

    def save(self, path: str | Path) -> Path:
        """Write an EXR (float32, lossless, AOVs as layers, provenance in the header)."""
        from .exr import write_exr

        return write_exr(path, self.rgb, aovs=self.aovs, attributes=self.metadata)


def integrator_dict(scene: Scene, technique: str, light: int | None = None) -> dict:
    """The integrator that renders ``technique`` on ``scene``, as a load_dict mapping.

    ``light`` restricts a local technique to one emitter (its index in the scene).
    """
    local = {"type": "local_phong", **scene.local_config}
    if light is not None:
        if technique not in ("local", "local_shadowed"):
            raise PhongkitError(f"only the local techniques can be restricted to one light, "
                                f"not {technique!r}")
        local["light"] = light
    hide = bool(local.get("hide_emitters", False))
    if technique == "local":
        return {**local, "shadows": False, "aovs": True}
    if technique == "local_shadowed":
        without_ambient = {k: v for k, v in local.items() if not k.startswith("Ia_")}
        return {**without_ambient, "shadows": True, "ambient": 0.0, "aovs": False}
    if technique == "direct":
        return {"type": "path", "max_depth": 2, "hide_emitters": hide}
    if technique == "global":
        return {"type": "path", "max_depth": -1, "hide_emitters": hide}
    raise PhongkitError(f"unknown technique {technique!r}; use one of {', '.join(TECHNIQUES)}")


def render(scene: Scene, technique: str = "local", *, spp: int | None = None,
           seed: int = 0, light: int | None = None) -> Image:
    """Render ``scene`` with ``technique`` (one Dr.Jit kernel launch).

    ``light``: render a local technique with only that emitter (index in the scene).
    """
    backend.ensure_ready()
    if scene.variant != mi.variant():
        raise PhongkitError(f"scene was loaded in variant {scene.variant} but "
                            f"{mi.variant()} is active; load it again after switching")
    config = integrator_dict(scene, technique, light)
    spp = scene.spp if spp is None else check_spp(spp)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise PhongkitError(f"seed must be an integer >= 0, got {seed!r}")

    integrator = mi.load_dict(config)
    start = time.perf_counter()
    tensor = mi.render(scene.mi_scene, integrator=integrator, spp=spp, seed=seed)
    pixels = np.array(tensor, dtype=np.float32)
    elapsed = time.perf_counter() - start

    aovs = {}
    if integrator.aov_names():
        for i, name in enumerate(AOV_NAMES):
            aovs[name] = np.ascontiguousarray(pixels[..., 3 + 3 * i: 6 + 3 * i])
    return Image(rgb=np.ascontiguousarray(pixels[..., :3]), technique=technique, spp=spp,
                 seed=seed, variant=mi.variant(), scene_name=scene.name,
                 scene_hash=scene.content_hash, aovs=aovs, time_s=elapsed)


def render_passes(scene: Scene, technique: str, *, spp: int, passes: int,
                  seed: int = 0, light: int | None = None) -> tuple[Image, np.ndarray]:
    """Render ``passes`` independent images (seeds seed, seed+1, ...) of ``spp`` each.

    Returns their mean (an Image of passes*spp samples, AOVs averaged too) and the
    per-pixel-channel variance of that mean, estimated from the spread of the passes:
    var_mean = sum_k (x_k - mean)^2 / (passes (passes - 1)).
    """
    if isinstance(passes, bool) or not isinstance(passes, int) or passes < 2:
        raise PhongkitError(f"passes must be an integer >= 2 to estimate a variance, "
                            f"got {passes!r}")
    images = [render(scene, technique, spp=spp, seed=seed + k, light=light)
              for k in range(passes)]
    return combine_passes(images)


def combine_passes(images: list[Image]) -> tuple[Image, np.ndarray]:
    """Independent renders of one technique -> (their mean, the variance of that mean).

    var_mean = sum_k (x_k - mean)^2 / (n (n - 1)); AOVs are averaged too.
    """
    stack = np.stack([img.rgb for img in images]).astype(np.float64)
    n = len(images)
    aovs = {name: np.mean([img.aovs[name] for img in images], axis=0, dtype=np.float64)
            .astype(np.float32) for name in images[0].aovs}
    first = images[0]
    mean = Image(rgb=stack.mean(axis=0).astype(np.float32), technique=first.technique,
                 spp=sum(img.spp for img in images), seed=first.seed, variant=first.variant,
                 scene_name=first.scene_name, scene_hash=first.scene_hash, aovs=aovs,
                 time_s=sum(img.time_s for img in images))
    return mean, (stack.var(axis=0, ddof=1) / n).astype(np.float32)
