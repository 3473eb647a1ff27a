"""Regenerate the corpus' binary assets (tiny textures and an SDF grid): run once, commit.

    python tests/corpus/assets/make_assets.py

The text assets (quad.ply, tetra.obj, curve.txt, materials.xml) are written by hand.
"""

from __future__ import annotations

from pathlib import Path

import mitsuba as mi
import numpy as np

HERE = Path(__file__).resolve().parent


def main() -> None:
    mi.set_variant("scalar_rgb")
    y, x = np.mgrid[0:4, 0:4]
    # A 4x4 colour texture (bitmap, projector) and a 8x4 environment map, both linear.
    colours = np.stack([x / 3, y / 3, 1 - x / 3], axis=-1).astype(np.float32)
    mi.Bitmap(colours).write(str(HERE / "texture.exr"))
    sky = np.concatenate([np.full((2, 8, 3), 1.5), np.full((2, 8, 3), 0.2)]).astype(np.float32)
    sky[0, 2] = 20.0  # a small bright spot, so the map is not uniform
    mi.Bitmap(sky).write(str(HERE / "envmap.exr"))
    # A tangent-space normal map tilting the normal a little, in [0, 1] encoding.
    tilt = np.stack([0.5 + 0.2 * (x % 2), 0.5 + 0.2 * (y % 2), np.ones_like(x)], axis=-1)
    mi.Bitmap(tilt.astype(np.float32)).write(str(HERE / "normals.exr"))
    # The signed distance to a sphere of radius 0.35 around the unit cube's centre.
    g = (np.mgrid[0:8, 0:8, 0:8] + 0.5) / 8 - 0.5
    sdf = (np.sqrt((g ** 2).sum(axis=0)) - 0.35).astype(np.float32)
    mi.VolumeGrid(sdf[..., None]).write(str(HERE / "sphere_sdf.vol"))


if __name__ == "__main__":
    main()
