"""Tessellate the Utah teapot into ``scenes/meshes/teapot.ply``.

Source data: Martin Newell's teapot (1975, public domain), the classic set of
32 bicubic Bezier patches over 306 control points, including the 4 bottom
patches (body 4x3, handle 2x2, spout 2x2, lid 4x2, bottom 4).  The data are
typed in below (0-based indices).

Usage::

    python scenes/tools/make_teapot.py [--subdiv N] [-o PATH]

Every patch is sampled on an (N+1) x (N+1) grid and split into 2*N*N
triangles.  Then, per part (pot = body + lid + bottom, handle, spout):

* vertices on patch seams are welded (positions equal within 1e-6 Newell
  units); the handle and spout are welded separately from the pot, so the
  point where the handle touches the body is not averaged into one normal;
* triangles that collapse at the lid apex and the bottom centre are dropped;
* triangle winding is made consistent across each edge-connected component
  and the component is turned outward;
* vertex normals are the area-weighted mean of the adjacent face normals
  (the Bezier derivative normal is undefined at the poles).

Coordinates: Newell's data are Z-up; the mesh is rotated to Y-up
(x, y, z) = (x_N, z_N, -y_N), so the spout points to +x and the handle to -x,
scaled uniformly so the total height is 1.0 (factor 1/3.15), placed with its
lowest point (the bottom centre) at y = 0 and its bounding box centred on
x = z = 0.  The body's axis of revolution is then the line x = -0.06890,
z = 0 (Newell x = 0; the spout reaches further than the handle).

Default (N = 12): 4658 vertices, 9120 triangles (268 kB), bounding box

    x [-1.02128, 1.02128]   (Newell x -3.0 at the handle .. 3.434 at the spout tip)
    y [ 0.00000, 1.00000]   (Newell z 0 .. 3.15, bottom centre .. lid apex)
    z [-0.63492, 0.63492]   (the body's radius, 2.0 in Newell units)

Texture coordinates: u goes around the pot's axis (or around the handle's
and the spout's tube), mirrored so it is continuous across the symmetry
plane z = 0 (pot: 0 on the +x side, 1 on the -x side); v runs along the
profile (pot: 0 at the bottom centre, 1 at the lid apex; handle: 1 at the
upper attachment, 0 at the lower; spout: 1 at the base, 0 at the tip).  Both
are continuous across the welded seams; at the two poles they are arbitrary.

What remains open (boundary edges, 16*N of them, 192 for N = 12):

* the lid/body rim: the lid ends at radius 1.3, the body's rim at radius
  1.4 (both at z_N = 2.4), so there is a thin annular slit around the lid
  (4N edges on each side);
* the spout is an open tube: its tip is a real opening (2N edges) and its
  base (2N edges) lies inside the body;
* both ends of the handle tube (2N edges each) lie inside the body.

So 6 boundary loops; only the rim slit and the spout tip can be seen (both
dark in renders: one looks through them at back faces).

The body + bottom, the lid, the handle and the spout are separate
edge-connected components; the handle and the spout penetrate the body rather
than being stitched to it.  Everything else is closed.

The output is deterministic: the same N gives the same bytes.
"""

from __future__ import annotations

import argparse
import sys
from collections import deque
from pathlib import Path

import numpy as np

# Martin Newell's teapot (1975), public domain: 32 bicubic Bezier patches
# (0-based indices into VERTICES, row-major 4x4) and 306 control points, Z up.
PATCHES = (
    # body: rim, upper body, lower body (4 patches each, around the axis)
    (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
    (3, 16, 17, 18, 7, 19, 20, 21, 11, 22, 23, 24, 15, 25, 26, 27),
    (18, 28, 29, 30, 21, 31, 32, 33, 24, 34, 35, 36, 27, 37, 38, 39),
    (30, 40, 41, 0, 33, 42, 43, 4, 36, 44, 45, 8, 39, 46, 47, 12),
    (12, 13, 14, 15, 48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59),
    (15, 25, 26, 27, 51, 60, 61, 62, 55, 63, 64, 65, 59, 66, 67, 68),
    (27, 37, 38, 39, 62, 69, 70, 71, 65, 72, 73, 74, 68, 75, 76, 77),
    (39, 46, 47, 12, 71, 78, 79, 48, 74, 80, 81, 52, 77, 82, 83, 56),
    (56, 57, 58, 59, 84, 85, 86, 87, 88, 89, 90, 91, 92, 93, 94, 95),
    (59, 66, 67, 68, 87, 96, 97, 98, 91, 99, 100, 101, 95, 102, 103, 104),
    (68, 75, 76, 77, 98, 105, 106, 107, 101, 108, 109, 110, 104, 111, 112, 113),
    (77, 82, 83, 56, 107, 114, 115, 84, 110, 116, 117, 88, 113, 118, 119, 92),
    # handle
    (120, 121, 122, 123, 124, 125, 126, 127, 128, 129, 130, 131, 132, 133, 134, 135),
    (123, 136, 137, 120, 127, 138, 139, 124, 131, 140, 141, 128, 135, 142, 143, 132),
    (132, 133, 134, 135, 144, 145, 146, 147, 148, 149, 150, 151, 68, 152, 153, 154),
    (135, 142, 143, 132, 147, 155, 156, 144, 151, 157, 158, 148, 154, 159, 160, 68),
    # spout
    (161, 162, 163, 164, 165, 166, 167, 168, 169, 170, 171, 172, 173, 174, 175, 176),
    (164, 177, 178, 161, 168, 179, 180, 165, 172, 181, 182, 169, 176, 183, 184, 173),
    (173, 174, 175, 176, 185, 186, 187, 188, 189, 190, 191, 192, 193, 194, 195, 196),
    (176, 183, 184, 173, 188, 197, 198, 185, 192, 199, 200, 189, 196, 201, 202, 193),
    # lid: knob, then lid proper
    (203, 203, 203, 203, 206, 207, 208, 209, 210, 210, 210, 210, 211, 212, 213, 214),
    (203, 203, 203, 203, 209, 216, 217, 218, 210, 210, 210, 210, 214, 219, 220, 221),
    (203, 203, 203, 203, 218, 223, 224, 225, 210, 210, 210, 210, 221, 226, 227, 228),
    (203, 203, 203, 203, 225, 229, 230, 206, 210, 210, 210, 210, 228, 231, 232, 211),
    (211, 212, 213, 214, 233, 234, 235, 236, 237, 238, 239, 240, 241, 242, 243, 244),
    (214, 219, 220, 221, 236, 245, 246, 247, 240, 248, 249, 250, 244, 251, 252, 253),
    (221, 226, 227, 228, 247, 254, 255, 256, 250, 257, 258, 259, 253, 260, 261, 262),
    (228, 231, 232, 211, 256, 263, 264, 233, 259, 265, 266, 237, 262, 267, 268, 241),
    # bottom
    (269, 269, 269, 269, 278, 279, 280, 281, 274, 275, 276, 277, 270, 271, 272, 273),
    (269, 269, 269, 269, 281, 288, 289, 290, 277, 285, 286, 287, 273, 282, 283, 284),
    (269, 269, 269, 269, 290, 297, 298, 299, 287, 294, 295, 296, 284, 291, 292, 293),
    (269, 269, 269, 269, 299, 304, 305, 278, 296, 302, 303, 274, 293, 300, 301, 270),
)

VERTICES = (
    (1.4, 0.0, 2.4), (1.4, -0.784, 2.4), (0.784, -1.4, 2.4), (0.0, -1.4, 2.4),
    (1.3375, 0.0, 2.53125), (1.3375, -0.749, 2.53125), (0.749, -1.3375, 2.53125),
    (0.0, -1.3375, 2.53125), (1.4375, 0.0, 2.53125), (1.4375, -0.805, 2.53125),
    (0.805, -1.4375, 2.53125), (0.0, -1.4375, 2.53125), (1.5, 0.0, 2.4), (1.5, -0.84, 2.4),
    (0.84, -1.5, 2.4), (0.0, -1.5, 2.4), (-0.784, -1.4, 2.4), (-1.4, -0.784, 2.4),
    (-1.4, 0.0, 2.4), (-0.749, -1.3375, 2.53125), (-1.3375, -0.749, 2.53125),
    (-1.3375, 0.0, 2.53125), (-0.805, -1.4375, 2.53125), (-1.4375, -0.805, 2.53125),
    (-1.4375, 0.0, 2.53125), (-0.84, -1.5, 2.4), (-1.5, -0.84, 2.4), (-1.5, 0.0, 2.4),
    (-1.4, 0.784, 2.4), (-0.784, 1.4, 2.4), (0.0, 1.4, 2.4), (-1.3375, 0.749, 2.53125),
    (-0.749, 1.3375, 2.53125), (0.0, 1.3375, 2.53125), (-1.4375, 0.805, 2.53125),
    (-0.805, 1.4375, 2.53125), (0.0, 1.4375, 2.53125), (-1.5, 0.84, 2.4), (-0.84, 1.5, 2.4),
    (0.0, 1.5, 2.4), (0.784, 1.4, 2.4), (1.4, 0.784, 2.4), (0.749, 1.3375, 2.53125),
    (1.3375, 0.749, 2.53125), (0.805, 1.4375, 2.53125), (1.4375, 0.805, 2.53125),
    (0.84, 1.5, 2.4), (1.5, 0.84, 2.4), (1.75, 0.0, 1.875), (1.75, -0.98, 1.875),
    (0.98, -1.75, 1.875), (0.0, -1.75, 1.875), (2.0, 0.0, 1.35), (2.0, -1.12, 1.35),
    (1.12, -2.0, 1.35), (0.0, -2.0, 1.35), (2.0, 0.0, 0.9), (2.0, -1.12, 0.9),
    (1.12, -2.0, 0.9), (0.0, -2.0, 0.9), (-0.98, -1.75, 1.875), (-1.75, -0.98, 1.875),
    (-1.75, 0.0, 1.875), (-1.12, -2.0, 1.35), (-2.0, -1.12, 1.35), (-2.0, 0.0, 1.35),
    (-1.12, -2.0, 0.9), (-2.0, -1.12, 0.9), (-2.0, 0.0, 0.9), (-1.75, 0.98, 1.875),
    (-0.98, 1.75, 1.875), (0.0, 1.75, 1.875), (-2.0, 1.12, 1.35), (-1.12, 2.0, 1.35),
    (0.0, 2.0, 1.35), (-2.0, 1.12, 0.9), (-1.12, 2.0, 0.9), (0.0, 2.0, 0.9),
    (0.98, 1.75, 1.875), (1.75, 0.98, 1.875), (1.12, 2.0, 1.35), (2.0, 1.12, 1.35),
    (1.12, 2.0, 0.9), (2.0, 1.12, 0.9), (2.0, 0.0, 0.45), (2.0, -1.12, 0.45),
    (1.12, -2.0, 0.45), (0.0, -2.0, 0.45), (1.5, 0.0, 0.225), (1.5, -0.84, 0.225),
    (0.84, -1.5, 0.225), (0.0, -1.5, 0.225), (1.5, 0.0, 0.15), (1.5, -0.84, 0.15),
    (0.84, -1.5, 0.15), (0.0, -1.5, 0.15), (-1.12, -2.0, 0.45), (-2.0, -1.12, 0.45),
    (-2.0, 0.0, 0.45), (-0.84, -1.5, 0.225), (-1.5, -0.84, 0.225), (-1.5, 0.0, 0.225),
    (-0.84, -1.5, 0.15), (-1.5, -0.84, 0.15), (-1.5, 0.0, 0.15), (-2.0, 1.12, 0.45),
    (-1.12, 2.0, 0.45), (0.0, 2.0, 0.45), (-1.5, 0.84, 0.225), (-0.84, 1.5, 0.225),
    (0.0, 1.5, 0.225), (-1.5, 0.84, 0.15), (-0.84, 1.5, 0.15), (0.0, 1.5, 0.15),
    (1.12, 2.0, 0.45), (2.0, 1.12, 0.45), (0.84, 1.5, 0.225), (1.5, 0.84, 0.225),
    (0.84, 1.5, 0.15), (1.5, 0.84, 0.15),
    # handle (120..160)
    (-1.6, 0.0, 2.025), (-1.6, -0.3, 2.025), (-1.5, -0.3, 2.25), (-1.5, 0.0, 2.25),
    (-2.3, 0.0, 2.025), (-2.3, -0.3, 2.025), (-2.5, -0.3, 2.25), (-2.5, 0.0, 2.25),
    (-2.7, 0.0, 2.025), (-2.7, -0.3, 2.025), (-3.0, -0.3, 2.25), (-3.0, 0.0, 2.25),
    (-2.7, 0.0, 1.8), (-2.7, -0.3, 1.8), (-3.0, -0.3, 1.8), (-3.0, 0.0, 1.8),
    (-1.5, 0.3, 2.25), (-1.6, 0.3, 2.025), (-2.5, 0.3, 2.25), (-2.3, 0.3, 2.025),
    (-3.0, 0.3, 2.25), (-2.7, 0.3, 2.025), (-3.0, 0.3, 1.8), (-2.7, 0.3, 1.8),
    (-2.7, 0.0, 1.575), (-2.7, -0.3, 1.575), (-3.0, -0.3, 1.35), (-3.0, 0.0, 1.35),
    (-2.5, 0.0, 1.125), (-2.5, -0.3, 1.125), (-2.65, -0.3, 0.9375), (-2.65, 0.0, 0.9375),
    (-2.0, -0.3, 0.9), (-1.9, -0.3, 0.6), (-1.9, 0.0, 0.6), (-3.0, 0.3, 1.35),
    (-2.7, 0.3, 1.575), (-2.65, 0.3, 0.9375), (-2.5, 0.3, 1.125), (-1.9, 0.3, 0.6),
    (-2.0, 0.3, 0.9),
    # spout (161..202)
    (1.7, 0.0, 1.425), (1.7, -0.66, 1.425), (1.7, -0.66, 0.6), (1.7, 0.0, 0.6),
    (2.6, 0.0, 1.425), (2.6, -0.66, 1.425), (3.1, -0.66, 0.825), (3.1, 0.0, 0.825),
    (2.3, 0.0, 2.1), (2.3, -0.25, 2.1), (2.4, -0.25, 2.025), (2.4, 0.0, 2.025),
    (2.7, 0.0, 2.4), (2.7, -0.25, 2.4), (3.3, -0.25, 2.4), (3.3, 0.0, 2.4),
    (1.7, 0.66, 0.6), (1.7, 0.66, 1.425), (3.1, 0.66, 0.825), (2.6, 0.66, 1.425),
    (2.4, 0.25, 2.025), (2.3, 0.25, 2.1), (3.3, 0.25, 2.4), (2.7, 0.25, 2.4),
    (2.8, 0.0, 2.475), (2.8, -0.25, 2.475), (3.525, -0.25, 2.49375), (3.525, 0.0, 2.49375),
    (2.9, 0.0, 2.475), (2.9, -0.15, 2.475), (3.45, -0.15, 2.5125), (3.45, 0.0, 2.5125),
    (2.8, 0.0, 2.4), (2.8, -0.15, 2.4), (3.2, -0.15, 2.4), (3.2, 0.0, 2.4),
    (3.525, 0.25, 2.49375), (2.8, 0.25, 2.475), (3.45, 0.15, 2.5125), (2.9, 0.15, 2.475),
    (3.2, 0.15, 2.4), (2.8, 0.15, 2.4),
    # lid (203..268); the +-0.002 points 204, 205, 215, 222 are unused
    (0.0, 0.0, 3.15), (0.0, -0.002, 3.15), (0.002, 0.0, 3.15), (0.8, 0.0, 3.15),
    (0.8, -0.45, 3.15), (0.45, -0.8, 3.15), (0.0, -0.8, 3.15), (0.0, 0.0, 2.85),
    (0.2, 0.0, 2.7), (0.2, -0.112, 2.7), (0.112, -0.2, 2.7), (0.0, -0.2, 2.7),
    (-0.002, 0.0, 3.15), (-0.45, -0.8, 3.15), (-0.8, -0.45, 3.15), (-0.8, 0.0, 3.15),
    (-0.112, -0.2, 2.7), (-0.2, -0.112, 2.7), (-0.2, 0.0, 2.7), (0.0, 0.002, 3.15),
    (-0.8, 0.45, 3.15), (-0.45, 0.8, 3.15), (0.0, 0.8, 3.15), (-0.2, 0.112, 2.7),
    (-0.112, 0.2, 2.7), (0.0, 0.2, 2.7), (0.45, 0.8, 3.15), (0.8, 0.45, 3.15),
    (0.112, 0.2, 2.7), (0.2, 0.112, 2.7), (0.4, 0.0, 2.55), (0.4, -0.224, 2.55),
    (0.224, -0.4, 2.55), (0.0, -0.4, 2.55), (1.3, 0.0, 2.55), (1.3, -0.728, 2.55),
    (0.728, -1.3, 2.55), (0.0, -1.3, 2.55), (1.3, 0.0, 2.4), (1.3, -0.728, 2.4),
    (0.728, -1.3, 2.4), (0.0, -1.3, 2.4), (-0.224, -0.4, 2.55), (-0.4, -0.224, 2.55),
    (-0.4, 0.0, 2.55), (-0.728, -1.3, 2.55), (-1.3, -0.728, 2.55), (-1.3, 0.0, 2.55),
    (-0.728, -1.3, 2.4), (-1.3, -0.728, 2.4), (-1.3, 0.0, 2.4), (-0.4, 0.224, 2.55),
    (-0.224, 0.4, 2.55), (0.0, 0.4, 2.55), (-1.3, 0.728, 2.55), (-0.728, 1.3, 2.55),
    (0.0, 1.3, 2.55), (-1.3, 0.728, 2.4), (-0.728, 1.3, 2.4), (0.0, 1.3, 2.4),
    (0.224, 0.4, 2.55), (0.4, 0.224, 2.55), (0.728, 1.3, 2.55), (1.3, 0.728, 2.55),
    (0.728, 1.3, 2.4), (1.3, 0.728, 2.4),
    # bottom (269..305)
    (0.0, 0.0, 0.0), (1.5, 0.0, 0.15), (1.5, 0.84, 0.15), (0.84, 1.5, 0.15),
    (0.0, 1.5, 0.15), (1.5, 0.0, 0.075), (1.5, 0.84, 0.075), (0.84, 1.5, 0.075),
    (0.0, 1.5, 0.075), (1.425, 0.0, 0.0), (1.425, 0.798, 0.0), (0.798, 1.425, 0.0),
    (0.0, 1.425, 0.0), (-0.84, 1.5, 0.15), (-1.5, 0.84, 0.15), (-1.5, 0.0, 0.15),
    (-0.84, 1.5, 0.075), (-1.5, 0.84, 0.075), (-1.5, 0.0, 0.075), (-0.798, 1.425, 0.0),
    (-1.425, 0.798, 0.0), (-1.425, 0.0, 0.0), (-1.5, -0.84, 0.15), (-0.84, -1.5, 0.15),
    (0.0, -1.5, 0.15), (-1.5, -0.84, 0.075), (-0.84, -1.5, 0.075), (0.0, -1.5, 0.075),
    (-1.425, -0.798, 0.0), (-0.798, -1.425, 0.0), (0.0, -1.425, 0.0), (0.84, -1.5, 0.15),
    (1.5, -0.84, 0.15), (0.84, -1.5, 0.075), (1.5, -0.84, 0.075), (0.798, -1.425, 0.0),
    (1.425, -0.798, 0.0),
)


# Parts: rows of patches along the profile (top to bottom for the pot, base to
# tip for handle and spout), each row a ring of patches around the part's
# axis.  The bottom patches run centre -> rim, i.e. upward: flagged reversed.
PARTS = (
    ("pot", (
        ((20, 21, 22, 23), False),  # lid knob
        ((24, 25, 26, 27), False),  # lid
        ((0, 1, 2, 3), False),  # rim
        ((4, 5, 6, 7), False),  # upper body
        ((8, 9, 10, 11), False),  # lower body
        ((28, 29, 30, 31), True),  # bottom
    )),
    ("handle", (((12, 13), False), ((14, 15), False))),
    ("spout", (((16, 17), False), ((18, 19), False))),
)

DEFAULT_SUBDIV = 12
WELD_TOL = 1e-6  # Newell units
NEWELL_HEIGHT = 3.15
DEFAULT_OUTPUT = Path(__file__).resolve().parents[1] / "meshes" / "teapot.ply"


def _bernstein(t: np.ndarray) -> list[np.ndarray]:
    s = 1.0 - t
    return [s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t]


def _eval_patch(ctrl: np.ndarray, n: int) -> np.ndarray:
    """Evaluate a 4x4 Bezier patch (rows = profile direction t, columns =
    ring direction s) on an (n+1) x (n+1) grid; returns [t, s, 3].

    Written as explicit products and sums (no BLAS) so the result is the
    same bit for bit wherever it runs."""
    g = np.arange(n + 1, dtype=np.float64) / n
    bt = _bernstein(g)
    bs = _bernstein(g)
    out = np.zeros((n + 1, n + 1, 3))
    for i in range(4):
        for j in range(4):
            w = bt[i][:, None] * bs[j][None, :]
            out += w[:, :, None] * ctrl[i, j][None, None, :]
    return out


def _grid_faces(n: int) -> np.ndarray:
    idx = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _weld(pos: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (representative index per welded vertex, map old -> new), the
    welded vertices numbered in order of first occurrence."""
    key = np.round(pos / tol).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return first[order], rank[inverse]


def _tessellate_part(rows, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ctrl_all = np.asarray(VERTICES, dtype=np.float64)
    g = np.arange(n + 1, dtype=np.float64) / n
    grid = _grid_faces(n)
    pos, uv, faces = [], [], []
    nrows = len(rows)
    for r, (ring, reversed_profile) in enumerate(rows):
        nk = len(ring)
        for k, p in enumerate(ring):
            ctrl = ctrl_all[np.asarray(PATCHES[p])].reshape(4, 4, 3)
            base = sum(len(x) for x in pos)
            pos.append(_eval_patch(ctrl, n).reshape(-1, 3))
            t = g[::-1] if reversed_profile else g
            ring_frac = (k + g) / nk
            u = 1.0 - np.abs(2.0 * ring_frac - 1.0)
            v = 1.0 - (r + t) / nrows
            uv.append(np.stack(np.broadcast_arrays(u[None, :], v[:, None]), -1).reshape(-1, 2))
            faces.append(grid + base)
    return np.concatenate(pos), np.concatenate(uv), np.concatenate(faces)


def _edge_table(faces: np.ndarray):
    nf = len(faces)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    fid = np.tile(np.arange(nf), 3)
    key = np.sort(directed, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return directed, fid, inv.ravel(), counts


def boundary_edge_count(faces: np.ndarray) -> int:
    """Number of edges used by exactly one triangle."""
    return int(np.sum(_edge_table(faces)[3] == 1))


def _orient(pos: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Make winding consistent across shared edges and turn every
    edge-connected component outward.  Returns (faces, component id per face,
    number of faces flipped with respect to the Bezier (ds x dt) order)."""
    directed, fid, inv, counts = _edge_table(faces)
    if np.any(counts > 2):
        raise RuntimeError(f"{int(np.sum(counts > 2))} non-manifold edges")
    order = np.argsort(inv, kind="stable")
    inv_s = inv[order]
    pair = np.flatnonzero(inv_s[1:] == inv_s[:-1])
    e0, e1 = order[pair], order[pair + 1]
    f0, f1 = fid[e0], fid[e1]
    # Same direction along the shared edge -> the two faces disagree.
    disagree = directed[e0, 0] == directed[e1, 0]
    nf = len(faces)
    adj: list[list[tuple[int, bool]]] = [[] for _ in range(nf)]
    for a, b, d in zip(f0.tolist(), f1.tolist(), disagree.tolist()):
        adj[a].append((b, d))
        adj[b].append((a, d))
    flip = np.zeros(nf, dtype=bool)
    comp = np.full(nf, -1, dtype=np.int64)
    ncomp = 0
    for seed in range(nf):
        if comp[seed] >= 0:
            continue
        comp[seed] = ncomp
        queue = deque([seed])
        while queue:
            f = queue.popleft()
            for g, d in adj[f]:
                want = bool(flip[f]) ^ d
                if comp[g] < 0:
                    comp[g] = ncomp
                    flip[g] = want
                    queue.append(g)
                elif flip[g] != want:
                    raise RuntimeError("mesh is not orientable")
        ncomp += 1
    out = faces.copy()
    out[flip] = out[flip][:, [0, 2, 1]]

    # Outward test per component: the face furthest along a direction d lies
    # on the convex hull, so an outward normal there has n . d > 0.
    p0, p1, p2 = (pos[out[:, i]] for i in range(3))
    nrm = np.cross(p1 - p0, p2 - p0)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    cen = (p0 + p1 + p2) / 3.0
    dirs = np.array(
        [(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)
         if (x, y, z) != (0, 0, 0)],
        dtype=np.float64,
    )
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    for c in range(ncomp):
        sel = np.flatnonzero(comp == c)
        proj = cen[sel] @ dirs.T  # [faces, dirs]
        best = sel[np.argmax(proj, axis=0)]
        vote = np.sum(np.einsum("ij,ij->i", nrm[best], dirs))
        if vote < 0:
            out[sel] = out[sel][:, [0, 2, 1]]
            flip[sel] = ~flip[sel]
    return out, comp, int(np.sum(flip))


def _vertex_normals(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    p0, p1, p2 = (pos[faces[:, i]] for i in range(3))
    fn = np.cross(p1 - p0, p2 - p0)  # length = 2 * area: area weighting
    vn = np.zeros_like(pos)
    for i in range(3):
        np.add.at(vn, faces[:, i], fn)
    length = np.linalg.norm(vn, axis=1, keepdims=True)
    if np.any(length == 0):
        raise RuntimeError("vertex without an adjacent face")
    return vn / length


def build_teapot(subdiv: int = DEFAULT_SUBDIV) -> dict:
    """Tessellate, weld, orient and normalise the teapot.  Returns a dict with
    float64 ``positions``, ``normals``, ``uvs``, int ``faces`` and ``stats``."""
    if subdiv < 1:
        raise ValueError("subdiv must be >= 1")
    all_pos, all_uv, all_faces = [], [], []
    offset = 0
    degenerate = 0
    for _name, rows in PARTS:
        pos, uv, faces = _tessellate_part(rows, subdiv)
        rep, remap = _weld(pos, WELD_TOL)
        faces = remap[faces]
        bad = (
            (faces[:, 0] == faces[:, 1])
            | (faces[:, 1] == faces[:, 2])
            | (faces[:, 2] == faces[:, 0])
        )
        degenerate += int(np.sum(bad))
        faces = faces[~bad]
        all_pos.append(pos[rep])
        all_uv.append(uv[rep])
        all_faces.append(faces + offset)
        offset += len(rep)
    pos = np.concatenate(all_pos)
    uv = np.concatenate(all_uv)
    faces = np.concatenate(all_faces)

    # Z-up -> Y-up (a proper rotation), unit height, bottom on y = 0,
    # bounding box centred on x = z = 0.
    pos = np.stack([pos[:, 0], pos[:, 2], -pos[:, 1]], axis=1)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    pos = (pos - np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])) / (hi[1] - lo[1])

    p0, p1, p2 = (pos[faces[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    if np.any(area < 1e-14):
        raise RuntimeError(f"{int(np.sum(area < 1e-14))} zero-area triangles left")

    faces, comp, flipped = _orient(pos, faces)
    normals = _vertex_normals(pos, faces)
    stats = {
        "subdiv": subdiv,
        "vertices": len(pos),
        "triangles": len(faces),
        "degenerate_removed": degenerate,
        "flipped": flipped,
        "components": int(comp.max()) + 1,
        "boundary_edges": boundary_edge_count(faces),
        "bbox_min": pos.min(axis=0),
        "bbox_max": pos.max(axis=0),
    }
    return {"positions": pos, "normals": normals, "uvs": uv, "faces": faces, "stats": stats}


def write_ply(path: Path, mesh: dict, comment: str = "") -> None:
    """Binary little-endian PLY: float x y z nx ny nz u v, uchar/int faces."""
    pos, nrm, uv, faces = mesh["positions"], mesh["normals"], mesh["uvs"], mesh["faces"]
    vert = np.concatenate([pos, nrm, uv], axis=1).astype("<f4")
    face = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face["n"] = 3
    face["idx"] = faces
    lines = ["ply", "format binary_little_endian 1.0"]
    if comment:
        lines.append(f"comment {comment}")
    lines.append(f"element vertex {len(vert)}")
    lines += [f"property float {c}" for c in ("x", "y", "z", "nx", "ny", "nz", "u", "v")]
    lines.append(f"element face {len(face)}")
    lines.append("property list uchar int vertex_indices")
    lines.append("end_header")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(("\n".join(lines) + "\n").encode("ascii"))
        f.write(vert.tobytes())
        f.write(face.tobytes())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subdiv", type=int, default=DEFAULT_SUBDIV,
                    help=f"segments per patch edge (default {DEFAULT_SUBDIV})")
    ap.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT,
                    help="output PLY (default scenes/meshes/teapot.ply)")
    args = ap.parse_args(argv)
    mesh = build_teapot(args.subdiv)
    write_ply(args.output, mesh,
              comment=f"Utah teapot (Martin Newell 1975), make_teapot.py --subdiv {args.subdiv}")
    s = mesh["stats"]
    lo, hi = s["bbox_min"], s["bbox_max"]
    print(f"wrote {args.output}: {s['vertices']} vertices, {s['triangles']} triangles "
          f"({s['degenerate_removed']} degenerate removed, {s['flipped']} flipped), "
          f"{s['components']} components, {s['boundary_edges']} boundary edges")
    print("bbox min " + " ".join(f"{x:.5f}" for x in lo)
          + "  max " + " ".join(f"{x:.5f}" for x in hi))
    return 0


if __name__ == "__main__":
    sys.exit(main())
