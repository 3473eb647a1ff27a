"""What the light-path channels and the one-pass comparison cost, in one process.

    python benchmarks/bench_light_paths.py [SCENE] [--res 256] [--spp 16] [--runs 5]
                                           [--compare-spp 16] [--pairs 3]
                                           [--skip-compare] [--groups]

1. Throughput of ``light_paths`` with all its channels, with none, and of Mitsuba's own
   ``path``: the same scene, film (box filter) and spp, kernels compiled first, runs
   interleaved (path, all, none, path, ...) so a drifting machine moves all three; the
   median of ``--runs``. Targets (issue 20): all channels <= 1.10x path's time, none
   <= 1.03x, each decided by a 90 % interval of the runs' own ratios (each against the
   path render just before it): met or missed only when the whole interval is on one
   side of the target, else undecided (``timing.verdict``). ``--groups``: light_paths
   with each channel group alone too (``emission``, ``lobes``, ``bounces``, ``lights``,
   ``whitted``, ``moments``), what each costs.
2. ``pk.compare`` wall time without a cache (local, local_shadowed, the light_paths
   reference, both validations and every metric) against one bare ``path`` render of the
   reference's spp, in ``--pairs`` interleaved pairs. Target <= 1.10x, decided the same
   way.

Exit status 1 if a target is missed, 2 if none is missed but one is undecided.
"""

from __future__ import annotations

import statistics
import sys
import time

import drjit as dr
import mitsuba as mi
import timing
from timing import timed_render

import phongkit as pk
from phongkit.rendering import integrator_dict

#: light_paths' channel groups (phongkit.plugins.light_paths.GROUPS: that module needs a
#: variant set before it is imported)
GROUPS = ("emission", "lobes", "bounces", "lights", "whitted", "moments")

TARGETS = {"light_paths (all channels)": 1.10, "light_paths (no channels)": 1.03}
COMPARE_TARGET = 1.10


def throughput(scene: pk.Scene, spp: int, runs: int, groups: bool = False
               ) -> dict[str, list[float]]:
    """Seconds of each render of each integrator, in run order, interleaved (``groups``:
    also light_paths with each channel group alone)."""
    integrators = {
        "path": mi.load_dict(integrator_dict(scene, "path")),
        "light_paths (all channels)": mi.load_dict(integrator_dict(scene, "global")),
        "light_paths (no channels)": mi.load_dict(integrator_dict(scene, "global",
                                                                  options={"channels": "none"})),
    }
    for group in GROUPS if groups else ():
        integrators[f"light_paths ({group} only)"] = mi.load_dict(integrator_dict(
            scene, "global", options={"channels": group}))
    for integrator in integrators.values():  # compile and cache the kernels
        timed_render(scene.mi_scene, integrator, spp, 0)
    times: dict[str, list[float]] = {name: [] for name in integrators}
    for run in range(runs):
        for name, integrator in integrators.items():
            times[name].append(timed_render(scene.mi_scene, integrator, spp, run + 1))
    return times


def compare_cost(scene: pk.Scene, spp: int, pairs: int
                 ) -> tuple[list[float], float, float, int]:
    """(the pairs' ratios, compare's median wall time, path's, the global spp) over ``pairs``
    runs of compare and of one path render of its global spp, taken in turn (compare,
    path, compare, ...) so that a drifting machine moves both sides of each ratio."""
    pk.compare(scene, spp=spp, global_spp=16)  # compile every kernel once
    path = mi.load_dict(integrator_dict(scene, "path"))
    compare_s, path_s, global_spp = [], [], 0
    for pair in range(pairs):
        start = time.perf_counter()
        comparison = pk.compare(scene, spp=spp, seed=pair)
        compare_s.append(time.perf_counter() - start)
        print("  compare timings (s):", ", ".join(f"{k} {v:.2f}" for k, v in
                                                  comparison.metrics["timings_s"].items()))
        global_spp = comparison.metrics["spp"]["global"]
        if pair == 0:
            timed_render(scene.mi_scene, path, global_spp, 0)
        path_s.append(timed_render(scene.mi_scene, path, global_spp, pair + 1))
        print(f"  pair {pair + 1}: compare {compare_s[-1]:.2f} s, path {path_s[-1]:.2f} s, "
              f"{compare_s[-1] / path_s[-1]:.3f}x")
    ratios = [c / p for c, p in zip(compare_s, path_s)]
    return ratios, statistics.median(compare_s), statistics.median(path_s), global_spp


def main() -> int:
    parser = timing.parser(__doc__)
    parser.add_argument("--compare-spp", type=int, default=None,
                        help="local spp of the compare run (default: the scene's; its "
                             "reference: 16x)")
    parser.add_argument("--pairs", type=int, default=3,
                        help="compare / path pairs to take the median ratio of")
    parser.add_argument("--skip-compare", action="store_true")
    parser.add_argument("--groups", action="store_true",
                        help="also light_paths with each channel group alone (what each "
                             "group of film channels and tallies costs)")
    args = parser.parse_args()

    scene = pk.load_scene(args.scene, res=args.res)
    samples = args.res * args.res * args.spp
    print(f"{scene.name}, {args.res}x{args.res}, {args.spp} spp, {scene.rfilter} filter, "
          f"{mi.variant()}, {dr.thread_count()} threads, median of {args.runs}")
    times = throughput(scene, args.spp, args.runs, groups=args.groups)
    seconds = {name: statistics.median(values) for name, values in times.items()}
    states = []
    for name, s in seconds.items():
        paired = [t / p for t, p in zip(times[name], times["path"])]
        target = TARGETS.get(name)
        line = f"runs {min(paired):.3f}-{max(paired):.3f}"
        if target is not None:
            line, state = timing.verdict(paired, target)
            states.append(state)
        print(f"  {name:<28} {samples / s / 1e6:7.2f} Msamples/s  {s * 1e3:8.1f} ms  "
              f"{s / seconds['path']:5.3f}x path (medians); {line}")
    if not args.skip_compare:
        compare_spp = args.compare_spp or pk.load_scene(args.scene).spp
        ratios, compare_s, path_s, global_spp = compare_cost(scene, compare_spp, args.pairs)
        line, state = timing.verdict(ratios, COMPARE_TARGET)
        states.append(state)
        print(f"  compare (spp {compare_spp}, global {global_spp}, no cache) "
              f"{compare_s:.2f} s vs path at {global_spp} spp {path_s:.2f} s (medians); "
              f"{line}")
    return 1 if False in states else (2 if None in states else 0)


if __name__ == "__main__":
    sys.exit(main())
