"""Throughput of the local Phong integrator against Mitsuba's own, in one process.

    python benchmarks/bench_integrators.py [SCENE] [--res 256] [--spp 16] [--runs 5]
                                           [--rfilter box|gaussian]

Every integrator renders the same scene, film and spp; each is run once to
compile its kernel (Dr.Jit caches it) and then ``--runs`` times; the median
time gives Msamples/s. Results are printed as ratios, with the targets:
``local`` >= 0.9x ``path`` max_depth=1 (the same primary ray and film: the floor)
and >= 1.0x Mitsuba's ``direct`` integrator; ``local_shadowed`` >= 0.9x ``path``
max_depth=2 (the same integral); and ``pk.render`` end to end (its AOVs split into numpy
arrays, the Image built) >= 1.0x ``mi.render`` of Mitsuba's ``direct`` converted to numpy;
the one render of local_phong's ``passes`` that gives compare its local, local_shadowed and
local_ao images >= 1.6x the throughput of the three renders it replaces (compare's AOVs
and AO rays on all four). Exit status 1 if a target is missed.
"""

from __future__ import annotations

import importlib
import statistics
import sys
import time

import mitsuba as mi
import numpy as np
import timing
from timing import timed_render

import phongkit as pk
from phongkit.rendering import integrator_dict

#: (label, ratio numerator, denominator, minimum)
TARGETS = [
    ("local / path(max_depth=1)", "local", "path_1", 0.9),
    ("local / direct", "local", "direct", 1.0),
    ("local_shadowed / path(max_depth=2)", "local_shadowed", "path_2", 0.9),
    ("pk.render local / direct (end to end)", "pk.render local", "direct to numpy", 1.0),
    ("local passes / the three renders", "local passes", "the three renders", 1.6),
]
#: The renders the passes replace (compare's, with their AOVs)
THREE = ("compare's local", "compare's local_shadowed", "compare's local_ao")


def time_render(scene: mi.Scene, integrator: mi.Integrator, spp: int, runs: int) -> float:
    """Median seconds of ``runs`` renders, after one that compiles the kernel."""
    timed_render(scene, integrator, spp, 0)
    return statistics.median(timed_render(scene, integrator, spp, run + 1)
                             for run in range(runs))


def main() -> int:
    parser = timing.parser(__doc__)
    parser.add_argument("--rfilter", default="box", choices=["box", "gaussian"])
    args = parser.parse_args()

    scene = pk.load_scene(args.scene, res=args.res, rfilter=args.rfilter)
    compare_module = importlib.import_module("phongkit.comparison")
    aovs = compare_module.LOCAL_AOVS
    ao_samples = max(1, -(-compare_module.AO_RAYS_PER_PIXEL // args.spp))
    integrators = {
        "local": integrator_dict(scene, "local"),
        "local_shadowed": integrator_dict(scene, "local_shadowed"),
        "direct": {"type": "direct"},
        "path_1": {"type": "path", "max_depth": 1},
        "path_2": {"type": "path", "max_depth": 2},
        "path_-1": {"type": "path", "max_depth": -1},
        THREE[0]: integrator_dict(scene, "local", options={"aovs": aovs}),
        THREE[1]: integrator_dict(scene, "local_shadowed", options={"aovs": aovs}),
        THREE[2]: integrator_dict(scene, "local_ao", options={"ao_samples": ao_samples}),
        "local passes": integrator_dict(scene, "local", options={
            "aovs": aovs, "passes": "shadowed, occluded", "ao_samples": ao_samples}),
    }
    samples = args.res * args.res * args.spp
    print(f"{scene.name}, {args.res}x{args.res}, {args.spp} spp, {args.rfilter} filter, "
          f"{mi.variant()}, median of {args.runs}")
    rate, seconds = {}, {}
    for name, config in integrators.items():
        seconds[name] = time_render(scene.mi_scene, mi.load_dict(config), args.spp, args.runs)
        rate[name] = samples / seconds[name] / 1e6
        print(f"  {name:<24} {rate[name]:8.2f} Msamples/s  ({seconds[name] * 1e3:7.1f} ms)")
    rate["the three renders"] = samples / sum(seconds[name] for name in THREE) / 1e6

    end_to_end = {
        "pk.render local": lambda seed: pk.render(scene, "local", spp=args.spp, seed=seed),
        "direct to numpy": lambda seed: np.asarray(mi.render(
            scene.mi_scene, integrator=mi.load_dict(integrators["direct"]), spp=args.spp,
            seed=seed)),
    }
    for name, work in end_to_end.items():
        work(0)
        times = []
        for run in range(args.runs):
            start = time.perf_counter()
            work(run + 1)
            times.append(time.perf_counter() - start)
        rate[name] = samples / statistics.median(times) / 1e6
        print(f"  {name:<24} {rate[name]:8.2f} Msamples/s  (end to end)")

    missed = 0
    print("ratios:")
    for label, num, den, minimum in TARGETS:
        ratio = rate[num] / rate[den]
        ok = ratio >= minimum
        missed += not ok
        print(f"  {label:<38} {ratio:5.2f}x  (target >= {minimum}x) {'ok' if ok else 'MISSED'}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
