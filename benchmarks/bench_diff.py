"""``phongkit diff`` on two large RGB EXRs: its wall time and peak memory.

    python benchmarks/bench_diff.py [--res 2048] [--metric abs] [--source DIR]

Writes two random RGB EXRs of ``--res`` x ``--res`` pixels (the test 1 % brighter than
the reference), runs ``python -m phongkit diff`` on them in a fresh process, and prints
its wall time and peak resident memory (the child's ``ru_maxrss``) against the pixel
data (both images as float32). ``--source DIR`` runs another checkout's phongkit (e.g.
``/work/main``) for a before/after. Targets: peak memory <= 6x the pixel data, and at
most 20 s at 2048x2048 for the default ``abs`` metric. Exit status 1 if missed.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from phongkit.exr import write_exr

MEMORY_FACTOR = 6.0
TARGET_S_AT_2048 = 20.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--res", type=int, default=2048)
    p.add_argument("--metric", default="abs")
    p.add_argument("--source", default=None, help="a phongkit checkout to run instead")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        ref = rng.random((args.res, args.res, 3), dtype=np.float32)
        a = write_exr(Path(tmp) / "ref.exr", ref)
        b = write_exr(Path(tmp) / "test.exr", ref * np.float32(1.01))
        pixel_bytes = 2 * ref.nbytes
        del ref
        env = dict(os.environ)
        if args.source:
            env["PYTHONPATH"] = args.source
        start = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "phongkit", "diff", str(a), str(b),
                              "--metric", args.metric, "--fail", "1"],
                             capture_output=True, text=True, env=env, cwd=tmp)
        # (cwd: `python -m` puts the working folder first on sys.path)
        seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024  # KiB on Linux
    if run.returncode not in (0, 1, 2):
        print(run.stdout + run.stderr)
        return 1
    print(f"phongkit diff --metric {args.metric}, {args.res}x{args.res} RGB"
          f"{' (' + args.source + ')' if args.source else ''}: {seconds:.2f} s, peak memory "
          f"{peak / 2**20:.0f} MiB = {peak / pixel_bytes:.2f}x the pixel data "
          f"({pixel_bytes / 2**20:.0f} MiB as float32); verdict "
          f"{run.stdout.strip().splitlines()[-1]}")
    time_target = TARGET_S_AT_2048 * (args.res / 2048) ** 2
    ok = peak <= MEMORY_FACTOR * pixel_bytes and seconds <= time_target
    if not ok:
        print(f"missed: targets <= {MEMORY_FACTOR:g}x the pixel data and <= "
              f"{time_target:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
