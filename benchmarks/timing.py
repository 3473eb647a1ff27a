"""What the benchmarks share: their command line and one timed render.

Benchmarks run from the repository (``python benchmarks/bench_*.py``), so this module is
imported as ``timing`` from their folder; it is not part of the package.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import drjit as dr
import mitsuba as mi

from phongkit.metrics import tail_sf

#: The confidence of the interval that decides a speed target.
CONFIDENCE = 0.90


def parser(doc: str, *, spp: int = 16) -> argparse.ArgumentParser:
    """SCENE [--res 256] [--spp N] [--runs 5]: a benchmark's common options."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("scene", nargs="?", default="cornell_box")
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--spp", type=int, default=spp)
    p.add_argument("--runs", type=int, default=5)
    return p


def timed_render(scene: mi.Scene, integrator: mi.Integrator, spp: int, seed: int) -> float:
    """Seconds of one ``mi.render``, kernel evaluated and the threads done."""
    start = time.perf_counter()
    image = mi.render(scene, integrator=integrator, spp=spp, seed=seed)
    dr.eval(image)
    dr.sync_thread()
    return time.perf_counter() - start


def ratio_interval(ratios: list[float], confidence: float = CONFIDENCE
                   ) -> tuple[float, float, float]:
    """(geometric mean, low, high): a Student-t interval of the paired ratios' mean log
    (each ratio taken against a render just before it, so drift moves both sides)."""
    logs = [math.log(r) for r in ratios]
    mean = statistics.fmean(logs)
    if len(logs) < 2:
        return math.exp(mean), 0.0, math.inf
    dof = len(logs) - 1
    low, high = 0.0, 100.0  # t quantile by bisection on the tail
    for _ in range(100):
        mid = (low + high) / 2
        low, high = (mid, high) if tail_sf(mid, dof) > (1 - confidence) / 2 else (low, mid)
    half = high * statistics.stdev(logs) / math.sqrt(len(logs))
    return math.exp(mean), math.exp(mean - half), math.exp(mean + half)


def verdict(ratios: list[float], target: float) -> tuple[str, bool | None]:
    """A speed target ``ratio <= target`` decided by the interval of the paired ratios:
    met when all of it is below, missed when all of it is above, else undecided (the
    machine's drift is larger than the margin; take more runs)."""
    mean, low, high = ratio_interval(ratios)
    state = True if high <= target else (False if low > target else None)
    word = {True: "met", False: "MISSED", None: "undecided"}[state]
    return (f"{mean:.3f}x, {CONFIDENCE:.0%} interval {low:.3f}-{high:.3f} over "
            f"{len(ratios)} runs (target <= {target}x): {word}"), state
