"""HDR-FLIP of several test images against one reference: phongkit.flip vs flip-evaluator.

    python benchmarks/bench_flip.py [--res 256] [--tests 8] [--runs 5] [--threads N]

What ``phongkit compare`` does for its ladder: one path-traced reference, several images
scored against it at the pinned exposures (-3, 4). Random-ish HDR pairs (values 0 to 50,
mostly dark; each test a noisy rescaling of the reference). Times, each the median of
``--runs``: flip-evaluator per call, and phongkit's ``FlipReference(reference)`` and
``.evaluate(test)``; also the largest difference of the means and maps. Target:
FlipReference + ``--tests`` evaluations <= 0.6 s at 256x256 (flip-evaluator: ~3 s).
``--threads``: the threads that evaluate a test's exposures at once (default: the cores,
as phongkit does; ``--threads 1`` for one at a time). Exit status 1 if it is missed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import flip_evaluator
import numpy as np

from phongkit import flip
from phongkit.flip import FlipReference

EXPOSURE = (-3.0, 4.0)
TARGET_S = 0.6


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--res", type=int, default=256)
    p.add_argument("--tests", type=int, default=8)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--threads", type=int, default=None)
    args = p.parse_args()
    if args.threads is not None:
        flip.set_threads(args.threads)
    rng = np.random.default_rng(0)
    reference = (50 * rng.random((args.res, args.res, 3)) ** 3).astype(np.float32)
    tests = [(reference * rng.uniform(0.7, 1.3, reference.shape)).astype(np.float32)
             for _ in range(args.tests)]

    oracle, build, each, total = [], [], [], []
    for _ in range(args.runs):
        start = time.perf_counter()
        ref = FlipReference(reference, EXPOSURE)
        built = time.perf_counter()
        ours = [ref.evaluate(t) for t in tests]
        done = time.perf_counter()
        build.append(built - start)
        each.append((done - built) / len(tests))
        total.append(done - start)
        start = time.perf_counter()
        theirs = flip_evaluator.evaluate(reference, tests[0], "HDR", applyMagma=False,
                                         parameters={"startExposure": EXPOSURE[0],
                                                     "stopExposure": EXPOSURE[1]})
        oracle.append(time.perf_counter() - start)
    mean_diff = abs(ours[0][0] - theirs[1])
    map_diff = float(np.abs(ours[0][1] - theirs[0][..., 0]).max())
    median = statistics.median
    print(f"{args.res}x{args.res}, {args.tests} tests, exposures {EXPOSURE}, "
          f"{flip._threads} thread(s), median of {args.runs}")
    print(f"  flip-evaluator        {median(oracle):.3f} s per call "
          f"({median(oracle) * args.tests:.2f} s for {args.tests})")
    print(f"  FlipReference(ref)    {median(build):.3f} s")
    print(f"  .evaluate(test)       {median(each):.3f} s each")
    print(f"  reference + {args.tests} tests  {median(total):.3f} s (target <= {TARGET_S} s)")
    print(f"  against flip-evaluator: mean {mean_diff:.1e}, map {map_diff:.1e}")
    return 0 if args.res != 256 or median(total) <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
