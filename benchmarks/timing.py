"""What the benchmarks share: their command line and one timed render.

Benchmarks run from the repository (``python benchmarks/bench_*.py``), so this module is
imported as ``timing`` from their folder; it is not part of the package.
"""

from __future__ import annotations

import argparse
import time

import drjit as dr
import mitsuba as mi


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
