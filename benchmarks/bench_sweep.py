"""Throughput of a sweep on a local Dask cluster against the same points one after another;
with ``--shared-reference``, what a sweep over the local model alone costs against one compare.

    python benchmarks/bench_sweep.py [SCENE] [--param light_y=0.1:0.85:16] [--res 64]
                                     [--spp 16] [--global-spp 2048] [--workers 2]
    python benchmarks/bench_sweep.py --shared-reference [SCENE] [--param ambient=0:0.2:5]
                                     [--res N] [--spp N] [--global-spp N] [--workers 2]
                                     [--no-pages] [--processes PAIRS]

Both runs do the same work per point: load the scene, compare, write the point's EXRs,
metrics.json and report page (``phongkit.sweeps.run_point``). The sequential run calls it
in this process, with Dr.Jit on every core; the sweep (``pk.sweep``) starts a
LocalCluster of ``--workers`` process workers, each with cores / workers Dr.Jit threads,
and its time includes starting and closing the cluster. One point is rendered first and
thrown away so that both find Dr.Jit's kernels compiled (the workers still import
phongkit and load them). The throughput ratio (points/s of the sweep over points/s of
the sequential run) has the target >= 0.9; exit status 1 below it.

``--shared-reference``: an ambient sweep (the param changes only the ``local_phong``
element) needs one path-traced reference for all its points. It times one comparison
(load, compare, save and page, no cache: ``run_point``) and the sweep of all the points
(a fresh local cluster, no cache given: the sweep's private one), after the same warm-up.
Target: the sweep costs <= 1.2x the one comparison, with exactly one reference rendered
(the distinct ``reference.made_by`` of the points' metrics.json); exit status 1
otherwise (``--no-pages``: without the report pages on both sides, one comparison
being what ``phongkit compare`` writes). A third run does the sweep's work without a
cluster: the points one after another in this process, on every core, their reference
rendered once into a cache; its CPU time is the least any scheduling of that work
needs. Both wall time and CPU time (this process and its reaped children, the local
workers) are reported: on a machine shared with other jobs the CPU time is the steadier
of the two. Without --res/--spp/
--global-spp the scene's own settings are used (the default compare).

``--shared-reference --processes PAIRS``: the same two as a user runs them, whole
processes, start-up included: ``phongkit report SCENE --no-cache`` against ``phongkit
sweep SCENE --param ... --no-cache`` (``--no-pages``: ``phongkit compare`` against the
sweep without pages), PAIRS interleaved pairs after one of each that compiles the kernels;
the target 1.2x decided by the 90 % interval of the pairs' ratios (``timing.verdict``:
exit status 1 missed, 2 undecided).
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import drjit as dr
import timing

import phongkit as pk

sw = importlib.import_module("phongkit.sweeps")
TARGET = 0.9
#: The shared-reference sweep may cost this much more than one comparison.
SHARED_TARGET = 1.2
NOT_REPRODUCIBLE = ("timings_s.", "cache.", "reference.", "point",
                    "validation.light_paths_vs_path.cached",
                    "validation.light_paths_vs_path.method")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default="cornell_box")
    parser.add_argument("--param", default=None,
                        help="default light_y=0.1:0.85:16, with --shared-reference "
                             "ambient=0:0.2:5")
    parser.add_argument("--res", type=int, default=None, help="default 64 (the scene's "
                        "with --shared-reference)")
    parser.add_argument("--spp", type=int, default=None)
    parser.add_argument("--global-spp", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--shared-reference", action="store_true")
    parser.add_argument("--no-pages", action="store_true",
                        help="with --shared-reference: no report page, neither for the one "
                             "comparison (as phongkit compare) nor for the sweep's points")
    parser.add_argument("--processes", type=int, default=0, metavar="PAIRS",
                        help="with --shared-reference: time phongkit report (compare) and "
                             "phongkit sweep as whole processes, PAIRS interleaved pairs")
    args = parser.parse_args()
    if args.shared_reference and args.processes:
        return shared_reference_processes(args)
    if args.shared_reference:
        return shared_reference(args)
    args.param = args.param or "light_y=0.1:0.85:16"
    args.res, args.spp = args.res or 64, args.spp or 16
    args.global_spp = args.global_spp or 2048

    name, values = sw.parse_param(args.param)
    settings = sw.Settings(spp=args.spp, global_spp=args.global_spp, res=(args.res, args.res))
    points = sw.plan_points([args.scene], {name: values})
    print(f"{len(points)} points of {args.scene} ({args.param}), {args.res}x{args.res}, "
          f"{args.spp} spp local, {args.global_spp} spp global; "
          f"{sw.cluster.available_cores()} cores")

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
    cores = sw.cluster.available_cores()
    print(f"  sweep, {args.workers} workers x {max(1, cores // args.workers)} "
          f"thread(s), cluster start included: {t_sweep:6.1f} s  "
          f"({len(points) / t_sweep:.3f} points/s)")
    print(f"  throughput ratio sweep / sequential: {ratio:.2f}x (target >= {TARGET}x); "
          f"same metrics: {'yes' if same else 'NO'}")
    return 0 if ratio >= TARGET and same else 1


def shared_reference(args: argparse.Namespace) -> int:
    """One comparison against a sweep whose points share one reference."""
    name, values = sw.parse_param(args.param or "ambient=0:0.2:5")
    res = None if args.res is None else (args.res, args.res)
    settings = sw.Settings(spp=args.spp, global_spp=args.global_spp, res=res)
    points = sw.plan_points([args.scene], {name: values})
    scene_s = "the scene's"
    print(f"{len(points)} points of {args.scene} ({name}={values}), res "
          f"{args.res or scene_s}, spp {args.spp or scene_s}, global spp "
          f"{args.global_spp or '16x spp'}; {args.workers} workers; "
          f"{sw.cluster.available_cores()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        sw.run_point(points[0], settings, str(out / "warm-up"), None, "", {})  # kernels

        start, cpu = time.perf_counter(), _cpu_s()
        one = sw.run_point(points[0], settings, str(out / "one"), None, "", {},
                           page=not args.no_pages)
        t_one, cpu_one = time.perf_counter() - start, _cpu_s() - cpu

        start, cpu = time.perf_counter(), _cpu_s()
        rows = pk.sweep(args.scene, {name: values}, spp=args.spp,
                        global_spp=args.global_spp, res=res, workers=args.workers,
                        out_dir=out / "sweep", pages=not args.no_pages)
        t_sweep, cpu_sweep = time.perf_counter() - start, _cpu_s() - cpu

        # The same points one after another in this process on every core, the reference
        # rendered once into a cache: the same work without a cluster. Its CPU time bounds
        # the sweep's from below, whatever the scheduling.
        start, cpu = time.perf_counter(), _cpu_s()
        serial = [sw.run_point(p, settings, str(out / "serial"), str(out / "cache"), "", {},
                               page=not args.no_pages) for p in points]
        t_serial, cpu_serial = time.perf_counter() - start, _cpu_s() - cpu
    if "error" in one or any("error" in r for r in rows + serial):
        failed = [r for r in rows + serial if "error" in r][:1]
        print(f"points failed: {one.get('error') or failed}")
        return 1
    # the renders this sweep made: one per distinct maker (run, process, time)
    rendered = len({(r["reference.made_by.run"], r["reference.made_by.pid"],
                     r["reference.made_by.time"]) for r in rows})
    ratio = t_sweep / t_one
    reference_s = one["metrics"]["timings_s"]["global"]
    print(f"  one comparison (its reference {reference_s:.1f} s): {t_one:6.1f} s wall, "
          f"{cpu_one:6.1f} s CPU")
    print(f"  sweep of {len(rows)} points, cluster start included: {t_sweep:6.1f} s wall, "
          f"{cpu_sweep:6.1f} s CPU, {rendered} reference render(s)")
    print(f"  sweep / one comparison: {ratio:.2f}x wall, {cpu_sweep / cpu_one:.2f}x CPU "
          f"(target <= {SHARED_TARGET}x)")
    print(f"  the same points in this process, one after another, one reference (cached): "
          f"{t_serial:6.1f} s wall, {cpu_serial:6.1f} s CPU = {t_serial / t_one:.2f}x wall, "
          f"{cpu_serial / cpu_one:.2f}x CPU: no scheduler does this work in less CPU")
    # What the points cost beyond the one reference (the part a sweep spreads over its
    # workers) against the one comparison's own work. The sweep's reference task renders
    # with every core, as the one comparison does, so the latter's reference time stands
    # for both.
    own_s = t_one - reference_s
    beyond_s = t_sweep - reference_s
    print(f"  beyond the reference: one comparison {own_s:.1f} s; the sweep {beyond_s:.1f} s "
          f"for {len(rows)} points = {beyond_s * args.workers / len(rows):.1f} s of a worker "
          f"per point (cluster start and index included), "
          f"{beyond_s * args.workers / len(rows) / own_s:.2f}x the comparison's own work")
    # where the time goes: the stages of the one comparison, summed over the sweep's points
    stages = one["metrics"]["timings_s"]
    summed = {k: sum(r.get(f"timings_s.{k}") or 0.0 for r in rows) for k in stages}
    print("  stage          one (s)   sweep, all points (s)")
    for stage, seconds in stages.items():
        print(f"  {stage:<14} {seconds:7.2f}   {summed[stage]:7.2f}")
    return 0 if ratio <= SHARED_TARGET and rendered == 1 else 1


def shared_reference_processes(args: argparse.Namespace) -> int:
    """``phongkit report`` (or ``compare``) against ``phongkit sweep``, whole processes."""
    param = args.param or "ambient=0:0.2:5"
    options: list[str] = []  # the sample settings given, as both commands take them
    for name, flag in (("res", "--res"), ("spp", "--spp"), ("global_spp", "--global-spp")):
        if getattr(args, name) is not None:
            options += [flag, str(getattr(args, name))]
    phongkit = [sys.executable, "-m", "phongkit"]
    with tempfile.TemporaryDirectory() as tmp:
        one_out, sweep_out = Path(tmp) / "one", Path(tmp) / "sweep"
        one = [*phongkit, "compare" if args.no_pages else "report", args.scene, "--no-cache",
               "-q", "-o", str(one_out), *options]
        many = [*phongkit, "sweep", args.scene, "--param", param, "--no-cache", "-q",
                "--workers", str(args.workers), "-o", str(sweep_out), *options,
                *(["--no-pages"] if args.no_pages else [])]
        print(f"{' '.join(one[2:])}\n  against {' '.join(many[2:])}\n"
              f"  {args.processes} interleaved pairs, after one of each")

        def wall_s(command: list[str], out: Path) -> float:
            shutil.rmtree(out, ignore_errors=True)  # a sweep resumes what its folder holds
            start = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True)
            return time.perf_counter() - start

        wall_s(one, one_out)  # compile (and cache) the kernels
        wall_s(many, sweep_out)
        ratios = []
        for pair in range(args.processes):
            t_one, t_sweep = wall_s(one, one_out), wall_s(many, sweep_out)
            ratios.append(t_sweep / t_one)
            print(f"  pair {pair + 1}: one {t_one:6.1f} s, sweep {t_sweep:6.1f} s, "
                  f"{ratios[-1]:.3f}x")
    line, state = timing.verdict(ratios, SHARED_TARGET)
    print(f"  sweep / one comparison, whole processes: {line}")
    return 0 if state else (1 if state is False else 2)


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (the workers)."""
    import resource

    own, children = (resource.getrusage(who) for who in (resource.RUSAGE_SELF,
                                                          resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _reproducible(row: dict) -> dict:
    # (the raster rungs' time per frame, ladder.K.time_ms, is a measurement too)
    return {k: v for k, v in row.items()
            if not k.startswith(NOT_REPRODUCIBLE) and not k.endswith(".time_ms")}


if __name__ == "__main__":  # the local cluster's workers are spawned: guard the entry point
    sys.exit(main())
