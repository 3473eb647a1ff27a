"""The pipeline's cost: ms per frame of each shading and of the shadow map vs local_phong.

    python benchmarks/bench_raster.py [SCENE] [--res 256] [--runs 5] [--shadow-map 1024]

One upload of the scene (phongkit.raster.pipeline.Rasteriser), then per shading the
fastest of ``--runs`` frames (the draw until the GPU is done; the first draw of each
program, where the driver compiles it, is not counted), the read-back, the shadow maps;
against ``local_phong`` at 1 spp (the same Dr.Jit kernel, median of ``--runs``, after a
warm-up render) with shadow rays off and on. On llvmpipe (a CPU) the rasteriser scales
with the triangle count, so it is not faster than Dr.Jit at 1 spp; on a GPU it would be.
"""

from __future__ import annotations

import statistics
import time

import mitsuba as mi
from timing import parser, timed_render

import phongkit as pk
from phongkit.raster.context import renderer_string
from phongkit.raster.pipeline import Rasteriser
from phongkit.rendering import integrator_dict


def main() -> int:
    p = parser(__doc__, spp=1)
    p.add_argument("--shadow-map", type=int, default=1024)
    args = p.parse_args()
    scene = pk.load_scene(args.scene, res=args.res)

    start = time.perf_counter()
    rasteriser = Rasteriser(scene, shadow_map=args.shadow_map)
    upload_ms = 1000 * (time.perf_counter() - start)
    print(f"{args.scene} at {args.res}x{args.res}: {rasteriser.geometry.n_triangles} "
          f"triangles on {renderer_string()} (context and upload {upload_ms:.0f} ms)")
    print(f"{'':24} {'frame ms':>9} {'read-back ms':>13} {'shadow map ms':>14}")
    for label, shading, shadows in (("raster flat", "flat", False),
                                    ("raster gouraud", "gouraud", False),
                                    ("raster phong", "phong", False),
                                    ("raster phong + shadow map", "phong", True)):
        frame = rasteriser.draw(shading, shadows, repeats=args.runs)
        shadow = min(rasteriser.draw_shadow_maps() for _ in range(args.runs)) if shadows else 0
        print(f"{label:<24} {frame.draw_ms:9.2f} {frame.read_ms:13.2f} {shadow:14.2f}")

    for label, shadows in (("local_phong 1 spp", False), ("local_phong 1 spp + rays", True)):
        config = integrator_dict(scene, "local", options={"shadows": shadows})
        integrator = mi.load_dict(config)
        timed_render(scene.mi_scene, integrator, args.spp, 0)  # compiles the kernel
        ms = 1000 * statistics.median(timed_render(scene.mi_scene, integrator, args.spp, seed)
                                      for seed in range(args.runs))
        print(f"{label:<24} {ms:9.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
