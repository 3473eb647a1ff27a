"""phongkit sweep: the grid, the analytic integrating-sphere sweep, resuming, interrupts and a
real Dask scheduler whose worker is killed mid-sweep.

Every sweep here is small (16x16, 16 spp local, 256 spp global): a point takes well under a
second once a worker is warm; starting a local cluster of two workers takes a few seconds.
"""

from __future__ import annotations

import csv
import importlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import phongkit as pk
from phongkit.cli import main
from phongkit.errors import PhongkitError
from phongkit.exr import read_exr
from phongkit.metrics import LUMINANCE_WEIGHTS

sw = importlib.import_module("phongkit.sweeps")  # the module; pk.sweep is its function
cluster = importlib.import_module("phongkit.cluster")
RHOS = [0.2, 0.5, 0.8]
SMALL = {"res": 16, "spp": 16, "global_spp": 256}
SMALL_ARGS = ["--res", "16", "--spp", "16", "--global-spp", "256"]
#: Metrics that differ between two runs of the same point by design.
NOT_REPRODUCIBLE = ("timings_s.", "cache.", "reference.",
                    # run now, or read with a cached reference
                    "validation.light_paths_vs_path.cached",
                    "validation.light_paths_vs_path.method")
BIN = Path(sys.executable).parent  # the venv's phongkit and dask commands


def reproducible(row: dict) -> dict:
    # the raster rungs' time per frame (ladder.K.time_ms) is a measurement too
    return {k: v for k, v in row.items()
            if not k.startswith(NOT_REPRODUCIBLE) and not k.endswith(".time_ms")}


# ----------------------------------------------------------------------
#  The grid
# ----------------------------------------------------------------------

@pytest.mark.parametrize("text, name, values", [
    ("rho=0.2,0.5,0.8", "rho", [0.2, 0.5, 0.8]),
    ("rho=0.1:0.9:5", "rho", [0.1, 0.3, 0.5, 0.7, 0.9]),
    ("spp=16:64:4", "spp", [16, 32, 48, 64]),
    ("x=0:1:1", "x", [0]),
    ("x=0.5:1:1", "x", [0.5]),
    ("light=1 1 1,2 2 2", "light", ["1 1 1", "2 2 2"]),
    ("form=classic,physical", "form", ["classic", "physical"]),
])
def test_parse_param(text, name, values):
    assert sw.parse_param(text) == (name, values)
    assert all(type(v) is type(w) for v, w in zip(sw.parse_param(text)[1], values))


@pytest.mark.parametrize("text, says", [
    ("rho", "malformed"), ("=0.5", "malformed"), ("2rho=1", "malformed"),
    ("rho=", "empty value"), ("rho=0.2,,0.5", "empty value"),
    ("rho=0:1:0", "positive integer"), ("rho=0:1:-3", "positive integer"),
    ("rho=0:1:2.5", "positive integer"), ("rho=a:1:3", "must be numbers"),
    ("rho=0:1", "must be numbers"),
])
def test_parse_param_errors(text, says):
    with pytest.raises(PhongkitError, match=says):
        sw.parse_param(text)


def test_grid_is_the_cartesian_product_in_order():
    points = sw.plan_points(["integrating_sphere", "cornell_box"],
                            {"ambient": [0, 0.1], "spp": [4, 8, 16]})
    assert len(points) == 2 * 2 * 3
    assert [p.index for p in points] == list(range(12))
    assert points[0].params == {"ambient": 0, "spp": 4}
    assert points[1].params == {"ambient": 0, "spp": 8}
    assert points[6].scene == "cornell_box"
    assert points[5].folder == "integrating_sphere/ambient=0.1,spp=16"
    assert len({p.folder for p in points}) == 12
    # values that are not safe in a file name keep distinct folders
    rgb = sw.plan_points(["cornell_box"], {"light": ["1 1 1", "1_1_1"]})
    assert rgb[0].folder != rgb[1].folder and " " not in rgb[0].folder


def test_flatten_metrics():
    flat = sw.flatten_metrics({"a": {"b": 1.5, "c": [1, 2, {"d": None}]}, "e": "x"})
    assert flat == {"a.b": 1.5, "a.c.0": 1, "a.c.1": 2, "a.c.2.d": None, "e": "x"}


# ----------------------------------------------------------------------
#  Bad input: one line, exit 2, before anything renders
# ----------------------------------------------------------------------

@pytest.mark.parametrize("args, says", [
    (["--param", "albedo=0.2,0.5"], "has no parameter 'albedo'; its <default> parameters: "
                                    "res, spp, rho, intensity, ambient"),
    (["--param", "rho"], "--param 'rho' is malformed"),
    (["--param", "rho=0.2,abc"], 'could not parse RGB value "abc" (at rho=abc); fix'),
    (["--param", "rho=0:1:0"], "N of START:STOP:N must be a positive integer"),
    (["--param", "rho=0.2", "--param", "rho=0.5"], "--param rho is given twice"),
    (["--param", "rho=0.2", "--workers", "0"], "--workers must be a positive integer"),
    (["--param", "rho=0.2", "--spp", "0"], "--spp must be a positive integer"),
    (["--param", "spp=4,8", "--spp", "8"], "spp is both swept and given as --spp"),
    (["--param", "rho=0.2", "--global-spp", "64", "--noise", "0.1"], "not both"),
    (["--param", "rho=0.2", "--scheduler", "localhost"], "is not a Dask scheduler address"),
    (["--param", "rho=0.2", "--scheduler", "tcp://127.0.0.1:{port}"],
     "cannot reach the Dask scheduler at tcp://127.0.0.1:{port} within 1 s"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, args, says):
    monkeypatch.setattr(cluster, "SCHEDULER_TIMEOUT_S", 1.0)
    port = _free_port()
    args = [a.format(port=port) for a in args]
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "integrating_sphere", *args, "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2
    assert err.startswith("phongkit: error: ") and "\n" not in err, err
    assert says.format(port=port) in err
    assert not out.exists(), "nothing is written for bad input"


def test_unwritable_output_folder(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "integrating_sphere", "--param", "rho=0.2",
              "-o", str(tmp_path / "file" / "out")])
    assert exit_info.value.code == 2
    assert "is not a writable folder" in capsys.readouterr().err


def test_a_point_that_fails_is_an_error_row(tmp_path):
    """A point that cannot be rendered returns its error and leaves nothing behind; the
    CSV and the index list it beside the finished points."""
    point = sw.plan_points(["integrating_sphere"], {"rho": ["abc"]})[0]
    result = sw.run_point(point, sw.Settings(res=(8, 8)), str(tmp_path), None, "", {})
    assert "could not parse" in result["error"] and "metrics" not in result
    assert not (tmp_path / point.folder).exists()
    assert not list(tmp_path.rglob("*.exr"))
    row = sw.make_row(point, None, result["error"])
    assert row == {"point": point.folder, "scene": "integrating_sphere", "rho": "abc",
                   "error": result["error"]}
    sw.write_csv(tmp_path / "sweep.csv", [row])
    assert list(csv.DictReader((tmp_path / "sweep.csv").open())) == [row]
    from phongkit.report.sweep_index import write_sweep_index

    page = write_sweep_index(tmp_path, [{"folder": point.folder, "scene": point.label,
                                         "params": point.params, "metrics": None,
                                         "error": result["error"]}], params=["rho"], total=3)
    html = page.read_text()
    assert f'data-failed="{point.folder}"' in html and "could not parse" in html
    assert 'data-done="0" data-failed="1" data-total="3"' in html


# ----------------------------------------------------------------------
#  The analytic sweep: the integrating sphere's indirect fraction is rho
# ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def sphere_sweep(tmp_path_factory):
    """rho in {0.2, 0.5, 0.8} on a local cluster of two workers, with a reference cache."""
    root = tmp_path_factory.mktemp("sphere")
    calls = []
    rows = pk.sweep("integrating_sphere", {"rho": RHOS}, **SMALL, workers=2,
                    out_dir=root / "out", cache=root / "cache",
                    progress=lambda *a: calls.append(a))
    return root / "out", rows, calls


def _indirect_fraction_standard_error(point: Path) -> float:
    """Standard error of f = 1 - D/G (D, G: summed luminance of direct and global) from the
    per-pixel variances of the two independent references (their EXRs' variance layer):
    var(f) = (D/G)^2 (var(D)/D^2 + var(G)/G^2). Channels are taken fully correlated
    (exact for this grey scene): sd(Y) = sum_c w_c sd_c."""
    ratio_variance = 0.0
    for technique in ("direct", "global"):
        image = read_exr(point / f"{technique}.exr")
        total = float((image.rgb @ LUMINANCE_WEIGHTS).sum())
        variance = float(((np.sqrt(image.aovs["variance"]) @ LUMINANCE_WEIGHTS) ** 2).sum())
        ratio_variance += variance / total**2
        if technique == "direct":
            direct = total
    return direct / total * math.sqrt(ratio_variance)


def test_a_cache_folder_given_as_a_path_holds_the_references(sphere_sweep):
    """(A Path has a .root, "/": the sweep once wrote its references there.)"""
    out, rows, _ = sphere_sweep
    assert len(list((out.parent / "cache").glob("*.exr"))) == len(rows)
    for row in rows:
        metrics = json.loads((out / row["point"] / "metrics.json").read_text())
        assert metrics["cache"]["dir"] == str((out.parent / "cache").resolve())


def test_indirect_fraction_equals_rho(sphere_sweep):
    """Each point: |indirect_fraction - rho| < 4 standard errors of its estimate (about
    1e-5 to 5e-4 here; at rho = 0.2 the global image is nearly noise-free)."""
    out, rows, _ = sphere_sweep
    assert [row["rho"] for row in rows] == RHOS
    for row in rows:
        fraction = row["decomposition.indirect_fraction"]
        standard_error = _indirect_fraction_standard_error(out / row["point"])
        assert 0 < standard_error < 2e-3
        assert abs(fraction - row["rho"]) < 4 * standard_error, \
            f"rho {row['rho']}: indirect fraction {fraction:.6f} +- {standard_error:.2g}"
        assert row["validation.local_shadowed_vs_direct.passed"] is True
        assert row["validation_passed"] is True
        # The point light at the centre of a closed sphere: no shadows, no leak.
        assert abs(row["decomposition.shadow_leak_fraction"]) < 1e-6


def test_rows_csv_and_pages(sphere_sweep):
    out, rows, calls = sphere_sweep
    assert [r["point"] for r in rows] == [f"integrating_sphere/rho={rho}" for rho in RHOS]
    on_disk = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(on_disk) == 3
    for row, written in zip(rows, on_disk):
        metrics = json.loads((out / row["point"] / "metrics.json").read_text())
        assert row["best_ambient.1"] == metrics["best_ambient"][1]
        assert row["noise.global_mrse"] == metrics["noise"]["global_mrse"]
        assert float(written["decomposition.indirect_fraction"]) == \
            row["decomposition.indirect_fraction"]  # full precision in the CSV
        assert written.keys() == row.keys()
        assert (out / row["point"] / "index.html").is_file()
    page = (out / "index.html").read_text()
    for row in rows:
        assert f'href="{row["point"]}/index.html"' in page
    assert 'src="plots/rho.svg"' in page and (out / "plots" / "rho.svg").is_file()
    assert "http://" not in page and "https://" not in page  # self-contained
    assert not (out / ".staging").exists()
    # progress: points done out of 3, with a rate and a time left once points finish
    assert calls[0] == ("sweep", 0, 3) and calls[-1][1:] == (3, 3)
    assert "points/min, ETA" in calls[-1][0]


# ----------------------------------------------------------------------
#  Resuming
# ----------------------------------------------------------------------

def test_second_run_renders_nothing(sphere_sweep, monkeypatch):
    out, rows, _ = sphere_sweep

    def no_cluster(**kwargs):
        raise AssertionError("a finished sweep must not start a cluster")

    monkeypatch.setattr(cluster, "dask_client", no_cluster)
    calls = []
    again = pk.sweep("integrating_sphere", {"rho": RHOS}, **SMALL, workers=2,
                     out_dir=out, progress=lambda *a: calls.append(a))
    assert again == rows
    assert calls == [("sweep", 3, 3)]


def test_only_unfinished_or_changed_points_render_again(sphere_sweep, tmp_path):
    """A point with a truncated metrics.json renders again (with its references from the
    shared cache); a different setting does not match any finished point."""
    out, rows, _ = sphere_sweep
    settings = sw.Settings(spp=16, global_spp=256, res=(16, 16))
    points = sw.plan_points(["integrating_sphere"], {"rho": RHOS})
    assert all(sw.finished_metrics(out, p, settings) is not None for p in points)
    other_seed = sw.Settings(spp=16, global_spp=256, res=(16, 16), seed=1)
    assert all(sw.finished_metrics(out, p, other_seed) is None for p in points)

    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    metrics_file = copy / rows[1]["point"] / "metrics.json"
    metrics_file.write_text(metrics_file.read_text()[:100])
    before = {r["point"]: (copy / r["point"] / "point.json").read_text() for r in rows}
    calls = []
    again = pk.sweep("integrating_sphere", {"rho": RHOS}, **SMALL, workers=1, out_dir=copy,
                     cache=out.parent / "cache", progress=lambda *a: calls.append(a))
    assert calls[0] == ("sweep", 2, 3) and calls[-1][1:] == (3, 3)
    after = {r["point"]: (copy / r["point"] / "point.json").read_text() for r in rows}
    assert [p for p in before if before[p] != after[p]] == [rows[1]["point"]]
    assert [reproducible(r) for r in again] == [reproducible(r) for r in rows]
    assert again[1]["cache.misses"] == 0 < again[1]["cache.hits"]  # all from the cache


# ----------------------------------------------------------------------
#  Ctrl-C and SIGTERM: the finished points are kept, the cluster closed, nothing half-written
# ----------------------------------------------------------------------

@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_interrupt_keeps_finished_points(tmp_path, how):
    """Ctrl-C in a terminal signals the whole foreground process group (the workers too);
    SIGTERM (``kill PID``) only the sweep. Either way: exit 130 (143 for SIGTERM), one
    line, the finished points in sweep.csv, no partial file, no worker left running."""
    out = tmp_path / "out"
    sweep = subprocess.Popen(
        [str(BIN / "phongkit"), "sweep", "cornell_box", "--param", "light_y=0.1:0.8:8",
         "--res", "32", "--spp", "16", "--global-spp", "1024", "--no-cache", "-o", str(out),
         "--workers", "2"], start_new_session=True, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "sweep.csv").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = _children(sweep.pid)
        assert workers, "the local cluster's worker processes"
        if how == "ctrl-c":
            os.killpg(sweep.pid, signal.SIGINT)
        else:
            sweep.send_signal(signal.SIGTERM)
        _, err = sweep.communicate(timeout=60)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    assert sweep.returncode == (130 if how == "ctrl-c" else 143)
    assert err.strip().startswith("phongkit: error: "
                                  + ("interrupted; " if how == "ctrl-c" else "terminated; "))
    assert "\n" not in err.strip() and "Traceback" not in err
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert 1 <= len(rows) < 8
    finished = sorted(p.parent.relative_to(out).as_posix()
                      for p in out.glob("cornell_box/*/point.json"))
    assert finished == sorted(r["point"] for r in rows)
    assert not (out / ".staging").exists()
    assert not list(out.rglob("*.tmp")) and not list(out.rglob(".phongkit-*"))
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(_alive(pid) for pid in workers), "the cluster's workers were left running"


# ----------------------------------------------------------------------
#  A real Dask scheduler; one worker killed with kill -9 mid-sweep
# ----------------------------------------------------------------------

@pytest.fixture
def dask_cluster(tmp_path):
    """`dask scheduler` and two `dask worker` processes (no nanny, one thread each) on
    127.0.0.1; stops exactly these processes afterwards."""
    scheduler_file = tmp_path / "scheduler.json"
    logs = tmp_path / "logs"
    logs.mkdir()
    started: dict[str, subprocess.Popen] = {}

    def start(name: str, *args: str) -> None:
        with (logs / f"{name}.log").open("w") as log:
            started[name] = subprocess.Popen([str(BIN / "dask"), *args], stdout=log,
                                             stderr=subprocess.STDOUT, cwd=tmp_path)

    try:
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0",
              "--no-dashboard", "--scheduler-file", str(scheduler_file))
        _wait_for(lambda: scheduler_file.is_file(), 60, "the scheduler file")
        address = json.loads(scheduler_file.read_text())["address"]
        for name in ("w1", "w2"):
            start(name, "worker", address, "--name", name, "--nthreads", "1", "--no-nanny",
                  "--host", "127.0.0.1", "--no-dashboard")
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, started
    finally:
        for process in started.values():
            if process.poll() is None:
                process.kill()
            process.wait(timeout=30)


def test_killed_worker_point_is_retried_elsewhere(dask_cluster, sphere_sweep, tmp_path):
    address, processes = dask_cluster
    out = tmp_path / "out"
    sweep = subprocess.Popen(
        [str(BIN / "phongkit"), "sweep", "integrating_sphere", "--param", "rho=0.2,0.5,0.8",
         *SMALL_ARGS, "-o", str(out), "--scheduler", address, "--cache-dir",
         str(tmp_path / "cache"), "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        from distributed import Client

        with Client(address, timeout=30) as client:
            names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}

            def busy_worker() -> tuple[str, str] | None:  # rendering a point
                return next(((a, points[0]) for a, keys in client.processing().items()
                             if a in names and (points := [
                                 k for k in keys if not k.startswith("phongkit-reference")])),
                            None)

            # killed as soon as it is seen: a point takes a few tenths of a second here
            victim, key = _wait_for(busy_worker, 60, "a worker processing a point")
            killed_pid, killed_point = processes[names[victim]].pid, _point_of(key)
            processes[names[victim]].send_signal(signal.SIGKILL)  # kill -9
            processes[names[victim]].wait(timeout=10)
        _, err = sweep.communicate(timeout=180)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    assert sweep.returncode == 0, err
    assert err == "", "nothing but the CLI's own lines on the terminal (-q: none)"
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [r["point"] for r in rows] == [f"integrating_sphere/rho={rho}" for rho in RHOS]
    for row in rows:
        assert (out / row["point"] / "index.html").is_file()
    # the point the killed worker was rendering was finished by the other one
    record = json.loads((out / killed_point / "point.json").read_text())
    assert record["rendered_by"]["pid"] not in (killed_pid, None)

    # The same numbers as the local run, bit for bit (same seeds; the CSV holds every
    # float at full precision).
    local = list(csv.DictReader((sphere_sweep[0] / "sweep.csv").open()))
    assert [reproducible(r) for r in rows] == [reproducible(r) for r in local]


# ----------------------------------------------------------------------
#  One reference per distinct reference, on parallel workers
# ----------------------------------------------------------------------

AMBIENTS = [0, 0.05, 0.1, 0.15, 0.2]


def test_five_points_sharing_a_reference_on_two_workers_render_it_once(tmp_path):
    """An ambient sweep changes the local model only: its 5 points need one reference.
    The sweep asks each point which reference it needs, renders each distinct one once as
    its own task (on both workers' cores), then runs the points on two workers at once
    (no cache given: the sweep's private one); every point reads that one render, and
    every metrics.json names the run and process that made it."""
    out = tmp_path / "out"
    stages: list[str] = []
    rows = pk.sweep("integrating_sphere", {"ambient": AMBIENTS}, **SMALL, workers=2,
                    out_dir=out, progress=lambda stage, done, total: stages.append(stage))
    assert [r["ambient"] for r in rows] == AMBIENTS and not any("error" in r for r in rows)
    assert any(s.startswith("sweep: rendering 1 of 1 reference(s) first") for s in stages)
    assert all(r["reference.cached"] is True for r in rows)
    assert len({r["reference.key"] for r in rows}) == 1
    made_by = {(r["reference.made_by.run"], r["reference.made_by.pid"],
                r["reference.made_by.time"]) for r in rows}
    assert len(made_by) == 1  # counted: one reference render
    workers = {json.loads((out / r["point"] / "point.json").read_text())["rendered_by"]["pid"]
               for r in rows}
    assert rows[0]["reference.made_by.pid"] in workers  # by one of the sweep's workers
    assert "phongkit sweep" in rows[0]["reference.made_by.command"]
    assert len({r["decomposition.indirect_fraction"] for r in rows}) == 1  # same reference
    assert len({r["local_vs_global.relmse"] for r in rows}) == 5  # other local renders
    assert not (out / ".staging").exists()  # the private cache is gone too
    page = (out / "index.html").read_text()
    assert page.count('data-reference="this sweep"') == 5  # rendered by it, ahead
    point_page = (out / rows[-1]["point"] / "index.html").read_text()
    assert 'id="reference" data-cached="true"' in point_page


def test_the_reference_task_renders_on_the_cores_of_the_workers_that_wait():
    """One distinct reference for two workers on a host: it takes both workers' cores;
    two references at once: each its share; never fewer than one thread."""
    from phongkit import cluster

    host = {socket.gethostname(): 2}
    cores = cluster.available_cores()
    assert cluster.threads_per_task(host, running=1) == cores
    assert cluster.threads_per_task(host, running=2) == max(1, cores // 2)
    assert cluster.threads_per_task(host) == max(1, cores // 2)
    assert cluster.threads_per_task({socket.gethostname(): 4 * cores}, running=9) == 1


def test_a_worker_process_gives_dr_jit_and_hdr_flip_its_share_of_the_cores(monkeypatch):
    import drjit as dr
    import mitsuba as mi

    from phongkit import cluster, flip

    cores, threads = cluster.available_cores(), dr.thread_count()
    monkeypatch.setattr(cluster, "_prepared_for", None)
    try:
        cluster.prepare_this_process(mi.variant(), {socket.gethostname(): cores})
        assert dr.thread_count() == 1 and flip._threads == 1
    finally:
        dr.set_thread_count(threads)
        flip.set_threads(flip.available_cores())


def _worker_config(keys: list[str]) -> dict:
    import dask

    return {key: dask.config.get(key) for key in keys}


def test_the_local_cluster_keeps_its_housekeeping_quiet():
    """The local cluster's scheduler and its spawned workers run with QUIET_CLUSTER (with
    Dask's defaults the idle cluster took 19 % of a core from the renders), and the
    configuration is Dask's own again after it."""
    import dask
    import distributed  # noqa: F401 - its import loads the defaults of its configuration

    from phongkit import cluster

    keys = list(cluster.QUIET_CLUSTER)
    defaults = {key: dask.config.get(key) for key in keys}
    assert defaults != cluster.QUIET_CLUSTER  # (else this test could not fail)
    with cluster.dask_client(workers=1, scheduler=None, n_points=1) as (client, _):
        in_worker = client.submit(_worker_config, keys, pure=False).result()
        on_scheduler = client.run_on_scheduler(_worker_config, keys)  # (in this process)
    assert in_worker == on_scheduler == cluster.QUIET_CLUSTER
    assert {key: dask.config.get(key) for key in keys} == defaults


def test_the_local_cluster_serves_no_dashboard_and_takes_no_known_port():
    """Another cluster's dashboard on port 8787: the sweep's own cluster warns of nothing
    (Dask starts its scheduler's HTTP server even without a dashboard, by default there:
    "Port 8787 is already in use", through pk.sweep)."""
    import socket
    import warnings

    from phongkit import cluster

    with socket.socket() as taken:
        try:
            taken.bind(("", 8787))
        except OSError:
            pass  # (taken already: all the better)
        taken.listen()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with cluster.dask_client(workers=1, scheduler=None, n_points=1) as (client, _):
                assert client.submit(abs, -1, pure=False).result() == 1
                info = client.scheduler_info()
    assert [str(w.message) for w in caught if issubclass(w.category, UserWarning)] == []
    assert info["services"].get("dashboard") != 8787  # (the HTTP server's name in Dask)


def _allocator_environment() -> dict:
    return {key: os.environ.get(key) for key in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")}


def test_the_local_workers_keep_glibcs_own_allocator_thresholds(monkeypatch):
    """Dask's nanny spawns workers with MALLOC_TRIM_THRESHOLD_=65536, which made every
    numpy temporary an mmap (a point's metrics 2.3x slower); the local cluster's workers
    run without it, and still with one OpenMP thread."""
    import dask
    import distributed  # noqa: F401 - its import loads the defaults of its configuration

    from phongkit import cluster

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # (not inherited either)
    default = dask.config.get("distributed.nanny.pre-spawn-environ")
    assert "MALLOC_TRIM_THRESHOLD_" in default  # Dask's default: else this cannot fail
    with cluster.dask_client(workers=1, scheduler=None, n_points=1) as (client, _):
        in_worker = client.submit(_allocator_environment, pure=False).result()
    assert in_worker == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1"}
    assert dask.config.get("distributed.nanny.pre-spawn-environ") == default


def test_no_local_worker_outlives_its_closed_cluster(monkeypatch):
    """A sweep reads what its points left on disk once its cluster is closed, so no
    worker may still be running then. Dask's close can return with a worker alive (here:
    a close that does nothing, and a worker busy in a task); dask_client ends it, and
    leaves this process's other children alone."""
    import multiprocessing

    from distributed import LocalCluster

    from phongkit import cluster

    bystander = multiprocessing.get_context("spawn").Process(
        target=time.sleep, args=(60,), name=cluster._WORKER_PROCESS_NAME)
    bystander.start()  # a child of this process from before the cluster: not the cluster's
    closes = []
    real_close = LocalCluster.close
    monkeypatch.setattr(LocalCluster, "close", lambda self, *a, **k: closes.append(self))
    monkeypatch.setattr(cluster, "WORKER_EXIT_S", 1.0)
    try:
        with cluster.dask_client(workers=1, scheduler=None, n_points=1) as (client, _):
            pids = list(client.run(os.getpid).values())
            busy = client.submit(time.sleep, 60, pure=False)  # past any patience
            _wait_for(lambda: busy.status == "pending" and any(client.processing().values()),
                      10, "the task to start")
        assert closes and pids
        assert not any(_alive(pid) for pid in pids), "a worker outlived its cluster"
        assert bystander.is_alive()
    finally:
        for local in closes:
            real_close(local)
        bystander.kill()
        bystander.join()


def test_ctrl_c_before_a_dask_call_starts_logs_no_traceback(monkeypatch):
    """Dask's sync() answers Ctrl-C with a cancel callback that raises a NameError when
    its coroutine had not started (its future unassigned), and tornado logged that with a
    traceback under the sweep's one line (seen in test_interrupt_keeps_finished_points).
    Reproduced here in order: the coroutine's first step queued, Ctrl-C, the cancel."""
    import logging
    import threading

    from distributed.utils import LoopRunner, sync

    from phongkit import cluster

    records: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    tornado_log = logging.getLogger("tornado.application")
    handler = Keep()
    tornado_log.addHandler(handler)
    tornado_log.addFilter(cluster._ABANDONED_CANCEL)  # what dask_client installs
    runner = LoopRunner(asynchronous=False)
    runner.start()
    try:
        waited = threading.Event()
        runner.loop.add_callback(lambda: waited.wait(2))  # the loop busy: f only queued
        real_wait = threading.Event.wait

        def ctrl_c(self, timeout=None):  # noqa: ANN001, ANN202 - Event.wait's signature
            if self is not waited:
                monkeypatch.setattr(threading.Event, "wait", real_wait)
                waited.set()
                raise KeyboardInterrupt
            return real_wait(self, timeout)

        async def work() -> int:
            return 1

        monkeypatch.setattr(threading.Event, "wait", ctrl_c)
        with pytest.raises(KeyboardInterrupt):
            sync(runner.loop, work)
        done = threading.Event()
        runner.loop.add_callback(done.set)  # after the cancel callback
        assert done.wait(5)
    finally:
        runner.stop()
        tornado_log.removeHandler(handler)
    assert not [r for r in records if r.levelno >= logging.ERROR], records
    # and any other record still passes
    other = logging.LogRecord("tornado.application", logging.ERROR, __file__, 1,
                              "Exception in callback %r", ("something else",), None)
    assert cluster._ABANDONED_CANCEL.filter(other)


def test_a_local_workers_heartbeat_into_the_closing_scheduler_logs_nothing(monkeypatch):
    """A heartbeat in flight while the sweep closes its cluster meets the closing
    scheduler: Dask's own Worker.heartbeat logs the OSError with a traceback, which
    reached the sweep's stderr under SIGTERM (seen in test_interrupt_keeps_finished_points,
    1 run in ~30). Here Worker.heartbeat itself runs against a scheduler that refuses the
    connection: with the preload's filter nothing is logged, without it the traceback."""
    import asyncio
    import logging
    from types import SimpleNamespace

    from distributed.worker import Worker

    from phongkit import cluster

    async def refused(**kwargs: object) -> dict:
        raise ConnectionRefusedError("the scheduler is closing")

    async def metrics() -> dict:
        return {}

    worker = SimpleNamespace(address="tcp://127.0.0.1:1", contact_address="tcp://127.0.0.1:1",
                             scheduler=SimpleNamespace(heartbeat_worker=refused),
                             get_metrics=metrics, active_keys=set(),
                             state=SimpleNamespace(tasks={}), extensions={})
    records: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    worker_log = logging.getLogger("distributed.worker")
    handler = Keep(logging.ERROR)
    worker_log.addHandler(handler)
    monkeypatch.setattr(cluster.os, "setpgid", lambda *args: None)  # not this process
    try:
        asyncio.run(Worker.heartbeat(worker))
        assert [r.getMessage() for r in records] == [
            "Failed to communicate with scheduler during heartbeat."]  # Dask's, unfiltered
        records.clear()
        cluster.dask_setup(worker)  # what each local worker runs first
        asyncio.run(Worker.heartbeat(worker))
        assert records == []
    finally:
        worker_log.removeHandler(handler)
        worker_log.removeFilter(cluster._HEARTBEAT_INTO_CLOSING)
    other = logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1,
                              "Compute Failed", (), (OSError, OSError("disk"), None))
    assert cluster._HEARTBEAT_INTO_CLOSING.filter(other)  # any other record passes


# ----------------------------------------------------------------------
#  One sweep per folder; other grids' rows; staging folders of live runs
# ----------------------------------------------------------------------

def test_a_second_sweep_into_the_same_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    with sw._one_sweep_at_a_time(out, "phongkit sweep first"):
        with pytest.raises(SystemExit) as exit_info:
            main(["sweep", "integrating_sphere", "--param", "rho=0.2", *SMALL_ARGS,
                  "-o", str(out)])
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and "\n" not in err
        assert f"another sweep is writing into {out.resolve()} (pid {os.getpid()}" in err
        assert "phongkit sweep first" in err and "choose another output folder" in err
    # released: the folder is free again; one that held nothing but the lock is removed
    with sw._one_sweep_at_a_time(out, "again"):
        (out / "sweep.csv").write_text("point\n")
    assert sorted(p.name for p in out.iterdir()) == [".sweep.lock", "sweep.csv"]


def test_another_grids_rows_are_not_overwritten(sphere_sweep, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(sphere_sweep[0], copy)
    before = (copy / "sweep.csv").read_text()
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "integrating_sphere", "--param", "rho=0.2", *SMALL_ARGS,
              "-o", str(copy)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert "sweep.csv lists 2 point(s) of another grid (e.g. integrating_sphere/rho=0.5)" in err
    assert (copy / "sweep.csv").read_text() == before


def test_only_staging_folders_of_dead_runs_are_removed(sphere_sweep, tmp_path):
    """A sweep starting in a folder removes what killed runs left in .staging, never the
    unfinished points of a run that is alive."""
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(sphere_sweep[0], copy)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    live = copy / ".staging" / f".phongkit-point-{os.getpid()}-0123abcd"
    gone = copy / ".staging" / f".phongkit-point-{dead}-0123abcd"
    for folder in (live, gone):
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text("{}")
    pk.sweep("integrating_sphere", {"rho": RHOS}, **SMALL, out_dir=copy)  # all finished
    assert live.is_dir() and not gone.exists()


# ----------------------------------------------------------------------
#  A point: compare -> save -> optional page; finished = a complete metrics.json
# ----------------------------------------------------------------------

def test_a_point_without_its_page_is_finished(tmp_path):
    point = sw.plan_points(["integrating_sphere"], {"rho": [0.5]})[0]
    settings = sw.Settings(res=(8, 8), spp=4, global_spp=16)
    result = sw.run_point(point, settings, str(tmp_path), None, "", {}, page=False)
    folder = tmp_path / point.folder
    assert "metrics" in result and (folder / "metrics.json").is_file()
    assert not (folder / "index.html").exists()
    assert sw.finished_metrics(tmp_path, point, settings) == result["metrics"]
    (folder / "global.exr").unlink()  # a file metrics.json lists is missing: not finished
    assert sw.finished_metrics(tmp_path, point, settings) is None


def test_a_point_compares_the_local_side_its_own_task_handed_over(tmp_path, monkeypatch):
    """render_point_local leaves the local side in a staging file; run_point compares it
    (the same numbers as rendering it itself), raises its warnings again and removes it.
    A file that cannot be read is rendered again, not an error."""
    point = sw.plan_points(["integrating_sphere"], {"rho": [0.5]})[0]
    settings = sw.Settings(res=(8, 8), spp=4, global_spp=16)
    itself = sw.run_point(point, settings, str(tmp_path / "itself"), None, "", {},
                          page=False)

    from phongkit import comparison
    from phongkit.cache import PhongkitWarning

    render_local_side = comparison.render_local_side

    def warning_side(*args, **kwargs):  # noqa: ANN202
        warnings.warn("a local warning", PhongkitWarning, stacklevel=2)
        return render_local_side(*args, **kwargs)

    monkeypatch.setattr(comparison, "render_local_side", warning_side)
    handed = sw.render_point_local(point, settings, str(tmp_path / "out"), {})
    monkeypatch.undo()
    assert Path(handed).name == sw.LOCAL_SIDE_FILE and Path(handed).is_file()
    assert Path(handed).parent.parent == tmp_path / "out" / sw.STAGING

    def no_local_renders(*args, **kwargs):  # noqa: ANN202
        raise AssertionError("the point rendered its local side again")

    monkeypatch.setattr(comparison, "render_local_side", no_local_renders)
    given = sw.run_point(point, settings, str(tmp_path / "out"), None, "", {}, page=False,
                         local_side=handed)
    monkeypatch.undo()
    assert not Path(handed).parent.exists()
    assert reproducible(sw.flatten_metrics(given["metrics"])) == reproducible(
        sw.flatten_metrics(itself["metrics"]))
    assert given["warnings"] == ["a local warning"]

    broken = tmp_path / "broken" / sw.LOCAL_SIDE_FILE
    broken.parent.mkdir()
    broken.write_bytes(b"not a pickle")
    again = sw.run_point(point, settings, str(tmp_path / "again"), None, "", {}, page=False,
                         local_side=str(broken))
    assert reproducible(sw.flatten_metrics(again["metrics"])) == reproducible(
        sw.flatten_metrics(itself["metrics"]))
    assert not broken.parent.exists()

    # another scene's local side (here another point's) is not compared: rendered again
    other = sw.plan_points(["integrating_sphere"], {"rho": [0.8]})[0]
    own = sw.run_point(other, settings, str(tmp_path / "own"), None, "", {}, page=False)
    handed = sw.render_point_local(point, settings, str(tmp_path / "out"), {})
    given = sw.run_point(other, settings, str(tmp_path / "mixed"), None, "", {}, page=False,
                         local_side=handed)
    assert "metrics" in given and not Path(handed).parent.exists()
    assert reproducible(sw.flatten_metrics(given["metrics"])) == reproducible(
        sw.flatten_metrics(own["metrics"]))


def test_a_point_that_cannot_load_hands_over_no_local_side(tmp_path):
    point = sw.plan_points(["integrating_sphere"], {"rho": ["abc"]})[0]
    assert sw.render_point_local(point, sw.Settings(res=(8, 8)), str(tmp_path), {}) is None
    assert not list(tmp_path.rglob("*.pickle"))


#: What the stand-in tasks below saw (module level: Dask pickles them by reference, so
#: in-process workers append here).
_TASKS_SEEN: list[tuple] = []


def _stand_in_local_side(point, *args, **kwargs):  # noqa: ANN202
    _TASKS_SEEN.append(("local", point.index, time.monotonic()))  # (when it started)
    time.sleep(0.05)
    if point.index == 3:
        raise RuntimeError("this local side fails")
    return f"side-{point.index}"


def _stand_in_comparison(point, *args, local_side=None, **kwargs):  # noqa: ANN202
    _TASKS_SEEN.append(("comparison", point.index, local_side))
    time.sleep(0.02 * (5 - point.index))
    return {"index": point.index, "metrics": {"rho": point.params["rho"]}, "warnings": []}


def test_the_points_tasks_wait_for_a_free_worker_local_sides_first(tmp_path, monkeypatch):
    """The sweep submits no more point tasks than the workers have threads (so none waits
    on a busy worker while another is idle), every local side before any comparison, and
    hands each comparison its own point's local side: None where that task failed."""
    from distributed import Client, LocalCluster

    points = sw.plan_points(["integrating_sphere"], {"rho": [0.1, 0.2, 0.3, 0.4, 0.5]})
    _TASKS_SEEN.clear()
    monkeypatch.setattr(sw, "render_point_local", _stand_in_local_side)
    monkeypatch.setattr(sw, "run_point", _stand_in_comparison)
    monkeypatch.setattr(sw, "_submit_references", lambda *args: {})
    results = sw._Results(points, tmp_path / "sweep.csv")
    meter = sw._Meter(lambda *a: None, len(points), 0)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as local, Client(local) as client:
        submitted, in_flight, submit = [], [], client.submit

        def counted_submit(*args, **kwargs):  # noqa: ANN202
            submitted.append(submit(*args, **kwargs))
            in_flight.append(sum(not future.done() for future in submitted))
            return submitted[-1]

        monkeypatch.setattr(client, "submit", counted_submit)
        sw._run_points(client, points, sw.Settings(), tmp_path, str(tmp_path), "", {},
                       results, meter, run="r", page=False)
    assert sorted(results.metrics) == [0, 1, 2, 3, 4]
    assert len(submitted) == len(_TASKS_SEEN) == 10
    assert max(in_flight) == 2  # one task per worker thread at a time
    assert [entry[0] for entry in _TASKS_SEEN] == ["local"] * 5 + ["comparison"] * 5
    assert {entry[1]: entry[2] for entry in _TASKS_SEEN if entry[0] == "comparison"} == {
        0: "side-0", 1: "side-1", 2: "side-2", 3: None, 4: "side-4"}


def _stand_in_reference(name: str, seconds: float) -> None:
    _TASKS_SEEN.append(("reference start", name, time.monotonic()))
    time.sleep(seconds)
    _TASKS_SEEN.append(("reference end", name, time.monotonic()))


def test_a_points_local_side_waits_for_its_own_reference_only(tmp_path, monkeypatch):
    """Points 0 and 1 need a slow reference, 2-4 a quick one: their local sides start on
    the worker the quick one frees while the slow one still renders; 0 and 1 after it."""
    from distributed import Client, LocalCluster

    points = sw.plan_points(["integrating_sphere"], {"rho": [0.1, 0.2, 0.3, 0.4, 0.5]})
    _TASKS_SEEN.clear()

    def references(client, todo, *args):  # noqa: ANN001, ANN202
        slow = client.submit(_stand_in_reference, "slow", 1.0, pure=False)
        quick = client.submit(_stand_in_reference, "quick", 0.05, pure=False)
        args[-1].extend([slow, quick])  # (the futures to cancel)
        return {0: slow, 1: slow, 2: quick, 3: quick, 4: quick}

    monkeypatch.setattr(sw, "render_point_local", _stand_in_local_side)
    monkeypatch.setattr(sw, "run_point", _stand_in_comparison)
    monkeypatch.setattr(sw, "_submit_references", references)
    results = sw._Results(points, tmp_path / "sweep.csv")
    meter = sw._Meter(lambda *a: None, len(points), 0)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as local, Client(local) as client:
        sw._run_points(client, points, sw.Settings(), tmp_path, str(tmp_path), "", {},
                       results, meter, run="r", page=False)
    assert sorted(results.metrics) == [0, 1, 2, 3, 4]
    slow_end = next(t for kind, name, t in _TASKS_SEEN if (kind, name) == ("reference end",
                                                                          "slow"))
    started = {i: t for kind, i, t in _TASKS_SEEN if kind == "local"}
    assert all(started[i] < slow_end for i in (2, 3, 4)), (started, slow_end)
    assert all(started[i] > slow_end for i in (0, 1)), (started, slow_end)


# ----------------------------------------------------------------------
#  Bugs of issue 19: one validation verdict; workers with scheduler in the API
# ----------------------------------------------------------------------

def test_sweep_exits_1_when_any_validation_fails(tmp_path, monkeypatch, capsys):
    """A point whose light_paths_vs_path check failed (local_shadowed_vs_direct passed):
    exit 1, as compare and report do on Comparison.validation_passed."""
    row = {"point": "integrating_sphere/rho=0.2", "scene": "integrating_sphere", "rho": 0.2,
           "validation.local_shadowed_vs_direct.passed": True,
           "validation.light_paths_vs_path.passed": False, "validation_passed": False}
    monkeypatch.setattr(sw, "sweep", lambda *args, **kwargs: [row])
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "integrating_sphere", "--param", "rho=0.2", "-o", str(tmp_path)])
    assert exit_info.value.code == 1
    assert "validation failed at 1 point(s)" in capsys.readouterr().err


def test_the_verdict_in_metrics_is_the_comparisons(sphere_sweep):
    from phongkit.comparison import validation_verdict

    out, rows, _ = sphere_sweep
    for row in rows:
        metrics = json.loads((out / row["point"] / "metrics.json").read_text())
        assert metrics["validation_passed"] is validation_verdict(metrics["validation"])
    assert validation_verdict({"a": {"passed": True}, "b": {"passed": False}}) is False
    assert validation_verdict({"a": {"passed": None}}) is None


def test_workers_with_a_scheduler_is_refused_by_the_api(tmp_path):
    with pytest.raises(PhongkitError, match="workers sizes the local cluster; with "
                                            "scheduler the cluster's own workers"):
        pk.sweep("integrating_sphere", {"rho": [0.2]}, workers=4,
                 scheduler="tcp://127.0.0.1:8786", out_dir=tmp_path / "out")
    with pytest.raises(PhongkitError, match="workers must be a positive integer"):
        pk.sweep("integrating_sphere", {"rho": [0.2]}, workers=0, out_dir=tmp_path / "out")
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------
#  A scheduler that accepts and never answers
# ----------------------------------------------------------------------

@pytest.fixture
def silent_listener():
    """A socket on 127.0.0.1 that accepts connections and never says a word."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    accepted = []

    def accept() -> None:
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:  # closed
                return

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}", accepted
    finally:
        server.close()
        for connection in accepted:
            connection.close()
        thread.join(timeout=5)


def test_a_silent_scheduler_times_out_within_the_limit(silent_listener, tmp_path, capsys,
                                                      monkeypatch):
    address, accepted = silent_listener
    monkeypatch.setattr(cluster, "SCHEDULER_TIMEOUT_S", 1.0)
    start = time.monotonic()
    with pytest.raises(SystemExit) as exit_info:
        main(["sweep", "integrating_sphere", "--param", "rho=0.2", *SMALL_ARGS,
              "--scheduler", address, "-o", str(tmp_path / "out")])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and "\n" not in err
    assert f"cannot reach the Dask scheduler at {address} within 1 s (TimeoutError)" in err
    assert accepted, "the listener was reached"
    # the scenes are loaded and checked first (a few seconds on a busy machine); the
    # handshake itself is held to its 1 s
    assert elapsed < 30
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------
#  Helpers
# ----------------------------------------------------------------------

def _point_of(key: str) -> str:
    """The point folder in a task key: "phongkit-<folder>-<token>" (its comparison) or
    "phongkit-local-<folder>-<token>" (its local side)."""
    return key.removeprefix("phongkit-").removeprefix("local-").rsplit("-", 1)[0]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(condition, timeout: float, what: str):  # noqa: ANN001, ANN202
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _children(pid: int) -> list[int]:
    children = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            children.append(int(stat.parent.name))
    return children


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
