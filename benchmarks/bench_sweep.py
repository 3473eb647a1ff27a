"""Throughput of a sweep on a local Dask cluster against the same points one after another.

    python benchmarks/bench_sweep.py [SCENE] [--param light_y=0.1:0.85:16] [--res 64]
                                     [--spp 16] [--global-spp 2048] [--workers 2]

Both runs do the same work per point: load the scene, compare, write the point's EXRs,
metrics.json and report page (``phongkit.sweep.run_point``). The sequential run calls it
in this process, with Dr.Jit on every core; the sweep (``pk.sweep``) starts a
LocalCluster of ``--workers`` process workers, each with cores / workers Dr.Jit threads,
and its time includes starting and closing the cluster. One point is rendered first and
thrown away so that both find Dr.Jit's kernels compiled (the workers still import
phongkit and load them). The throughput ratio (points/s of the sweep over points/s of
the sequential run) has the target >= 0.9; exit status 1 below it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
from pathlib import Path

import drjit as dr

import phongkit as pk

sw = importlib.import_module("phongkit.sweep")
TARGET = 0.9
NOT_REPRODUCIBLE = ("timings_s.", "cache.", "point")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default="cornell_box")
    parser.add_argument("--param", default="light_y=0.1:0.85:16")
    parser.add_argument("--res", type=int, default=64)
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--global-spp", type=int, default=2048)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    name, values = sw.parse_param(args.param)
    settings = sw.Settings(spp=args.spp, global_spp=args.global_spp, res=(args.res, args.res))
    points = sw.plan_points([args.scene], {name: values})
    print(f"{len(points)} points of {args.scene} ({args.param}), {args.res}x{args.res}, "
          f"{args.spp} spp local, {args.global_spp} spp global; {sw.available_cores()} cores")

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        # warm-up: compile the kernels once (Dr.Jit keeps them on disk too)
        warm = sw.plan_points([args.scene], {name: values[:1]})[0]
        sw.run_point(warm, settings, str(out / "warm-up"), None, "", {})

        start = time.perf_counter()
        sequential = [sw.run_point(p, settings, str(out / "sequential"), None, "", {})
                      for p in points]
        t_sequential = time.perf_counter() - start
        threads = dr.thread_count()

        start = time.perf_counter()
        rows = pk.sweep(args.scene, {name: values}, spp=args.spp, global_spp=args.global_spp,
                        res=args.res, workers=args.workers, out_dir=out / "sweep")
        t_sweep = time.perf_counter() - start

    failed = [r for r in sequential if "error" in r] + [r for r in rows if "error" in r]
    if failed:
        print(f"points failed: {failed[:2]}")
        return 1
    same = all(_reproducible(sw.make_row(p, r["metrics"])) == _reproducible(row)
               for p, r, row in zip(points, sequential, rows))
    ratio = t_sequential / t_sweep
    print(f"  sequential, one process, {threads} Dr.Jit threads: {t_sequential:6.1f} s  "
          f"({len(points) / t_sequential:.3f} points/s)")
    print(f"  sweep, {args.workers} workers x {max(1, sw.available_cores() // args.workers)} "
          f"thread(s), cluster start included: {t_sweep:6.1f} s  "
          f"({len(points) / t_sweep:.3f} points/s)")
    print(f"  throughput ratio sweep / sequential: {ratio:.2f}x (target >= {TARGET}x); "
          f"same metrics: {'yes' if same else 'NO'}")
    return 0 if ratio >= TARGET and same else 1


def _reproducible(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith(NOT_REPRODUCIBLE)}


if __name__ == "__main__":  # the local cluster's workers are spawned: guard the entry point
    sys.exit(main())
