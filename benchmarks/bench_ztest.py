"""Calibration of the moment-based z-test that validates local_shadowed against direct.

    python benchmarks/bench_ztest.py [--seeds 200] [--res 32] [--spp 64] [--global-spp 1024]

For each seed, the validation ``compare`` runs when a scene has an area light (and so
cannot be checked bitwise): ``local_shadowed`` (variance from its second moments) against
the ``direct`` channels of an independent light_paths reference (variance from
``m2.direct``), a per-pixel Student-t test with min(spp) - 1 degrees of freedom at
Sidak-corrected alpha 0.01, passing when >= 99.75 % of the pixel-channels pass. Prints
the fraction of clean seeds that pass (target >= 99 %) and of seeds with the local
render 5 % too bright that fail (the test's power). Not run by CI.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import textwrap
from pathlib import Path

import phongkit as pk
from phongkit.comparison import GLOBAL_SEED_OFFSET, direct_of, render_reference
from phongkit.rendering import Image
from phongkit.validation import validate_local

SCENE = """<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 2.5, 4" target="0, 0.3, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{res}"/><integer name="height" value="{res}"/></film>
    <sampler type="independent"><integer name="sample_count" value="4"/></sampler></sensor>
  <shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>
    <bsdf type="phong"><rgb name="diffuse_reflectance" value="0.6, 0.5, 0.4"/>
      <rgb name="specular_reflectance" value="0.3"/><float name="exponent" value="20"/></bsdf></shape>
  <shape type="cube"><transform name="to_world"><scale value="0.4"/><translate y="0.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf></shape>
  <shape type="rectangle"><transform name="to_world"><scale value="0.5"/><rotate x="1" angle="90"/>
      <translate y="2.5"/></transform><emitter type="area"><rgb name="radiance" value="8"/></emitter></shape>
  <emitter type="point"><point name="position" value="1, 3, 1"/><rgb name="intensity" value="6"/></emitter>
</scene>"""


def brighter(image: Image, factor: float) -> Image:
    return Image(rgb=image.rgb * factor, technique=image.technique, spp=image.spp,
                 seed=image.seed, variant=image.variant, variance=image.variance * factor**2)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--res", type=int, default=32)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--global-spp", type=int, default=1024)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "area_and_point.xml"
        path.write_text(textwrap.dedent(SCENE.format(res=args.res)))
        scene = pk.load_scene(path)
        clean = biased = 0
        for seed in range(args.seeds):
            shadowed = pk.render(scene, "local_shadowed", spp=args.spp, seed=seed,
                                 options={"aovs": "terms, moments"})
            direct = direct_of(render_reference(scene, spp=args.global_spp,
                                                seed=seed + GLOBAL_SEED_OFFSET))
            clean += bool(validate_local(scene, "physical", shadowed, direct, seed)["passed"])
            biased += not validate_local(scene, "physical", brighter(shadowed, 1.05), direct,
                                         seed)["passed"]
            print(f"\r  {seed + 1}/{args.seeds} seeds", end="", file=sys.stderr)
        print(file=sys.stderr)
    n = args.seeds
    print(f"{args.res}x{args.res}, local {args.spp} spp, reference {args.global_spp} spp, "
          f"area + point light, {n} seeds")
    print(f"  clean renders pass: {clean}/{n} = {100 * clean / n:.1f} % (target >= 99 %)")
    print(f"  5 % too bright fails: {biased}/{n} = {100 * biased / n:.1f} %")
    return 0 if clean >= 0.99 * n else 1


if __name__ == "__main__":
    sys.exit(main())
