"""Sweeps: one comparison per point of a parameter grid, run on Dask distributed.

``sweep(scenes, params={"rho": [0.2, 0.5, 0.8]}, ...)`` takes the cartesian product of the
scenes and the values of their XML ``<default>`` parameters (and of ``res`` and ``spp``),
runs :func:`~phongkit.comparison.compare` once per point and writes, under ``out_dir``:

* ``<scene>/<name>=<value>,.../``: the point's comparison (EXRs, ``terms/``,
  ``metrics.json``), ``point.json`` (what was rendered, for resuming) and, unless
  ``pages=False``, its report page ``index.html``;
* ``sweep.csv``: one row per point, the parameters and every scalar of metrics.json with
  flattened names (``decomposition.indirect_fraction``, ``best_ambient.0``), rewritten
  atomically each time a point finishes;
* ``index.html``: plots of the main metrics against each swept parameter and a table
  linking every point's page.

The steps: plan the grid and check every input before anything renders; lock the output
folder (one sweep at a time writes there; a second is refused, as is a grid that would
drop another grid's rows from ``sweep.csv``); skip the points a previous run finished;
start a Dask cluster (:mod:`phongkit.cluster`); submit the points' tasks; collect the
results as they finish.

Each task loads its scene itself (Mitsuba objects do not pickle: only names, paths and
parameters travel), compares, saves the comparison into a staging folder, writes the page
(optional) and renames the folder into place, so a point is either complete or absent,
and a retried point (its worker was killed) simply renders again. A point is finished
when its metrics.json is complete and the files it lists exist. Points that need the same
reference (a sweep over the local model's settings) render it once: a first task per
point says which reference it needs (:func:`reference_of_point`), each distinct one the
cache lacks is rendered by a task of its own on the cores of the workers that wait for it
(:func:`render_point_reference`), and the points, which Dask starts after it, read it from
the cache (two renders of one key never run at once anyway:
:meth:`~phongkit.cache.ReferenceCache.claim`); without a cache the sweep uses a private
one inside the output folder, removed at the end. Each point is two tasks: its local side
(the local renders and raster frames, :func:`render_point_local`, handed over in a file in
the staging folder) and its comparison (:func:`run_point`), which any worker can take: in
halves, the points keep every worker busy to the end (a sweep of 5 points on 2 workers
otherwise ends with one point on one core). With ``scheduler``, the output folder,
the cache and the scene files must be on a filesystem that every worker sees. The local
cluster spawns its workers: a script that calls :func:`sweep` needs an
``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import collections
import csv
import hashlib
import io
import itertools
import json
import math
import os
import pickle
import re
import shutil
import socket
import threading
import time
import uuid
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import __version__, arguments, cluster, files
from .arguments import command_line
from .cache import PhongkitWarning, ReferenceCache
from .errors import InvalidValueError, PhongkitError
from .progress import Progress, silent
from .scenes import SCENES_DIR, Scene, load_scene, parse_resolution, resolve_scene_path

try:
    import fcntl
except ImportError:  # not POSIX: sweeps into one folder are not kept apart
    fcntl = None

if TYPE_CHECKING:
    from distributed import Client

    from .comparison import LocalSide

__all__ = ["sweep", "parse_param", "parse_values", "flatten_metrics", "SweepInterrupted",
           "DEFAULT_OUT_DIR"]

DEFAULT_OUT_DIR = "reports/sweep"
#: How often a sweep says how long its reference renders have taken (s).
REFERENCE_PROGRESS_S = 2.0
#: Parameters that are not ``<default>``s of the file but load_scene's own overrides.
SCENE_OVERRIDES = ("res", "spp")
#: metrics.json sections that are documentation or file lists, the same for every point:
#: left out of the CSV rows (they stay in each point's metrics.json).
NOT_IN_ROWS = ("formulas", "files")
#: Keys a finished point's metrics.json must have (anything less is re-rendered).
REQUIRED_METRICS = ("scene", "decomposition", "local_vs_global", "best_ambient",
                    "validation_passed", "reference")
POINT_FILE = "point.json"
STAGING = ".staging"
#: Held (flock) by the sweep writing into the folder; says who that is.
LOCK_FILE = ".sweep.lock"
#: How the API names its options in messages; the CLI passes its own (:data:`CLI_NAMES`).
NAMES = {name: name for name in ("spp", "global_spp", "noise", "seed", "workers",
                                 "scheduler")}
CLI_NAMES = {**arguments.CLI_NAMES, "seed": "--seed", "workers": "--workers",
             "scheduler": "--scheduler"}


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped the sweep; the finished points and their rows are kept.
    ``signal`` is the interruption itself (a KeyboardInterrupt, or phongkit's
    ``interrupts.Terminated`` for SIGTERM)."""

    def __init__(self, rows: list[dict], total: int, out_dir: Path,
                 signal: KeyboardInterrupt | None = None) -> None:
        super().__init__(f"sweep interrupted: {len(rows)} of {total} points finished")
        self.rows, self.total, self.out_dir = rows, total, out_dir
        self.signal = signal


# ======================================================================
#  The grid
# ======================================================================

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_PARAM_HELP = "give NAME=V1,V2,... or NAME=START:STOP:N, e.g. rho=0.2,0.5,0.8 or rho=0.1:0.9:5"


def parse_param(text: str) -> tuple[str, list]:
    """``"rho=0.2,0.5"`` -> ``("rho", [0.2, 0.5])``; ``"rho=0:1:5"`` -> 5 values from 0 to 1.

    Parameters
    ----------
    text
        ``NAME=V1,V2,...`` or ``NAME=START:STOP:N``, as ``phongkit sweep --param`` takes it.

    Returns
    -------
    tuple[str, list]
        The name and its values (see :func:`parse_values`).

    Raises
    ------
    PhongkitError
        A malformed text or value.
    """
    name, equals, spec = text.partition("=")
    name = name.strip()
    if not equals or not _NAME.fullmatch(name):
        raise PhongkitError(f"--param {text!r} is malformed; {_PARAM_HELP}")
    return name, parse_values(name, spec)


def parse_values(name: str, spec: str) -> list:
    """A parameter's values: ``V1,V2,...`` (numbers or text; an rgb value is written
    with spaces, ``light=1 1 1,2 2 2``) or ``START:STOP:N`` (N evenly spaced numbers).

    Parameters
    ----------
    name
        The parameter's name, for the messages.
    spec
        The values, as above.

    Returns
    -------
    list
        Numbers or text, one per value.

    Raises
    ------
    PhongkitError
        An empty value or a malformed range.
    """
    spec = spec.strip()
    if ":" in spec:
        return _range_values(name, spec)
    texts = [v.strip() for v in spec.split(",")]
    if not spec or "" in texts:
        raise PhongkitError(f"--param {name}={spec} has an empty value; {_PARAM_HELP}")
    return [_scalar(v) for v in texts]


def _range_values(name: str, spec: str) -> list:
    parts = spec.split(":")
    start, stop = (_scalar(p.strip()) for p in parts[:2]) if len(parts) == 3 else (None, None)
    count = _scalar(parts[2].strip()) if len(parts) == 3 else None
    if not all(isinstance(v, (int, float)) for v in (start, stop)):
        raise PhongkitError(f"--param {name}={spec}: START and STOP of START:STOP:N must be "
                            f"numbers; {_PARAM_HELP}")
    if not isinstance(count, int) or count <= 0:
        raise PhongkitError(f"--param {name}={spec}: N of START:STOP:N must be a positive "
                            f"integer, got {parts[2].strip()!r}; e.g. {name}=0.1:0.9:5")
    values = np.linspace(float(start), float(stop), count)
    if all(isinstance(v, int) for v in (start, stop)) and np.all(values == np.round(values)):
        return [int(v) for v in values]
    return [float(f"{v:.12g}") for v in values]  # 0.3, not 0.30000000000000004


def _scalar(text: str) -> object:
    """'3' -> 3, '0.5' -> 0.5, anything else stays text (rgb values, 'true', names)."""
    for kind in (int, float):
        try:
            value = kind(text)
        except ValueError:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            break
        return value
    return text


@dataclass(frozen=True)
class Point:
    """One point of the grid: what a worker needs to render it (names, not objects)."""

    index: int
    scene: str            # a bundled name or an absolute path to the XML file
    label: str            # the scene's folder name (its stem, made unique)
    params: dict          # NAME -> value, in the order they were swept
    folder: str           # "<label>/<name>=<value>,...", relative to the output folder


def plan_points(scenes: Sequence[str], params: Mapping[str, Sequence]) -> list[Point]:
    """The cartesian grid: every scene with every combination of the values, in order."""
    from .report import unique_names

    names = list(params)
    labels = unique_names([resolve_scene_path(scene).stem for scene in scenes])
    points = []
    for scene, label in zip(scenes, labels):
        for values in itertools.product(*(params[n] for n in names)):
            combination = dict(zip(names, values))
            points.append(Point(index=len(points), scene=_portable_scene(scene), label=label,
                                params=combination,
                                folder=f"{label}/{_folder_name(combination)}"))
    return points


def _portable_scene(scene: str) -> str:
    """Bundled scenes travel by name (each worker finds its own copy), files by path."""
    path = resolve_scene_path(scene)
    return path.stem if path == SCENES_DIR / f"{path.stem}.xml" and path.stem == scene \
        else str(path)


def _folder_name(combination: Mapping[str, object]) -> str:
    """``rho=0.2,light_y=0.5``; values that are not file-name safe get a short hash."""
    if not combination:
        return "defaults"
    text = ",".join(f"{k}={v}" for k, v in combination.items())
    safe = re.sub(r"[^A-Za-z0-9_.=,+-]", "_", text)
    if safe != text:
        safe += "~" + hashlib.sha256(text.encode()).hexdigest()[:8]
    return safe


# ======================================================================
#  Settings shared by every point
# ======================================================================

@dataclass(frozen=True)
class Settings:
    """The comparison options every point uses (recorded in point.json for resuming)."""

    spp: int | None = None
    global_spp: int | None = None
    noise: float | None = None
    seed: int = 0
    res: tuple[int, int] | None = None
    variant: str | None = None
    materials: str = "original"


def _check_override_values(params: Mapping[str, Sequence], settings: Settings) -> None:
    """``res`` and ``spp`` may be swept, but not also given as options."""
    for name in SCENE_OVERRIDES:
        if name not in params:
            continue
        if getattr(settings, name) is not None:
            raise PhongkitError(f"{name} is both swept and given as --{name}; drop one")
        for value in params[name]:
            if name == "spp":
                arguments.check_spp(value, f"--param spp={value}")
            else:
                parse_resolution(value)


# ======================================================================
#  One point (runs on a Dask worker)
# ======================================================================

#: One render at a time per worker process, however many threads the worker has:
#: Dr.Jit already spreads one render over the threads it was given.
_ONE_POINT_AT_A_TIME = threading.Lock()


def run_point(point: Point, settings: Settings, out_dir: str, cache_dir: str | None,
              command: str, workers_per_host: Mapping[str, int], *, run: str | None = None,
              page: bool = True, local_side: str | None = None) -> dict:
    """Load, compare, save and publish one point (its page too, with ``page``); returns
    its metrics (or the error that stopped it) and the warnings it raised, which the
    client re-issues. ``run`` names the sweep in the references it makes;
    ``local_side`` is the file that :func:`render_point_local` left (without it, or
    where it cannot be read, the point renders its local side itself)."""
    from .comparison import compare

    out = Path(out_dir)
    staging: Path | None = None
    with _ONE_POINT_AT_A_TIME, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            cluster.prepare_this_process(settings.variant, workers_per_host)
            scene = load_point_scene(point, settings)
            cache = (ReferenceCache(cache_dir, run=run, command=command) if cache_dir
                     else None)
            comparison = compare(scene, spp=settings.spp, global_spp=settings.global_spp,
                                 noise=settings.noise, seed=settings.seed, cache=cache,
                                 local_side=_take_local_side(local_side, scene, settings))
            # ---------------- compare -> save -> the optional page, then publish -------
            staging = _point_staging(out)
            comparison.save(staging)
            if page:
                from .report import write_page

                write_page(comparison, staging, command=command,
                           index_href="../../index.html")
            record = {"point": _identity(point, settings), "rendered_by": _who_renders()}
            _write_json(staging / POINT_FILE, record)
            _publish(staging, out / point.folder)
        except (PhongkitError, OSError) as e:
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)
            message = str(e) if isinstance(e, PhongkitError) else (
                f"cannot write the point into {out} ({e.strerror or e}); with --scheduler "
                "the output folder must be on a filesystem every worker sees")
            return {"index": point.index, "error": message, "warnings": []}
    metrics = json.loads(json.dumps(comparison.metrics))  # exactly what metrics.json holds
    return {"index": point.index, "metrics": metrics,
            "warnings": [str(w.message) for w in caught if _ours(w)]}


# ----------------------------------------------------------------------
#  A point's local side, its own task
# ----------------------------------------------------------------------

#: The file a point's local side is handed over in, inside its own staging folder.
LOCAL_SIDE_FILE = "local_side.pickle"
#: A point's two tasks.
LOCAL_SIDE, COMPARISON = "local side", "comparison"


def render_point_local(point: Point, settings: Settings, out_dir: str,
                       workers_per_host: Mapping[str, int]) -> str | None:
    """Render the point's local side (:func:`phongkit.comparison.render_local_side`) into a
    staging folder of its own; returns the file, for the point's comparison task on any
    worker, or None where the point cannot be rendered (that task then says why). The
    warnings its renders raised travel in the file."""
    from .comparison import render_local_side

    with _ONE_POINT_AT_A_TIME:
        try:
            cluster.prepare_this_process(settings.variant, workers_per_host)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the comparison task loads it and says them
                scene = load_point_scene(point, settings)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                side = render_local_side(scene, spp=settings.spp, seed=settings.seed)
            handed = _point_staging(Path(out_dir)) / LOCAL_SIDE_FILE
            data = pickle.dumps((side, [w.message for w in caught if _ours(w)]),
                                protocol=pickle.HIGHEST_PROTOCOL)
            files.atomic_write(handed, data)
        except (PhongkitError, OSError):
            return None
    return str(handed)


def _take_local_side(handed: str | None, scene: Scene, settings: Settings) -> LocalSide | None:
    """The local side in ``handed`` (then the file is removed), its warnings raised again
    here; None without one, where it cannot be read, or where it was not rendered from
    this ``scene`` (its content hash) at the settings' spp and seed: then the point
    renders it itself."""
    if handed is None:
        return None
    path = Path(handed)
    try:
        side, messages = pickle.loads(path.read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError):
        return None
    finally:
        shutil.rmtree(path.parent, ignore_errors=True)
    spp = scene.spp if settings.spp is None else settings.spp
    if not side.made_for(scene, spp, settings.seed):
        return None
    for message in messages:
        warnings.warn(message, stacklevel=2)
    return side


# ----------------------------------------------------------------------
#  The references, ahead of the points
# ----------------------------------------------------------------------

def reference_of_point(point: Point, settings: Settings, cache_dir: str,
                       workers_per_host: Mapping[str, int]) -> str | None:
    """The cache key of the reference ``point`` needs, or None when the cache has it
    already or the point cannot load (its own task then says why)."""
    from .comparison import reference_key

    with _ONE_POINT_AT_A_TIME, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the point's own task reports them
        try:
            cluster.prepare_this_process(settings.variant, workers_per_host)
            scene = load_point_scene(point, settings)
            key = ReferenceCache.key(**reference_key(scene, **_reference_arguments(
                scene, settings)))
        except PhongkitError:
            return None
    return None if ReferenceCache(cache_dir).path(key).exists() else key


def render_point_reference(point: Point, settings: Settings, cache_dir: str, command: str,
                           workers_per_host: Mapping[str, int], *, run: str,
                           running: int) -> None:
    """Render the reference ``point`` needs into the cache, for it and every point that
    shares it. ``running`` such tasks run at once, so each takes its host's cores shared
    by them only: the workers whose points wait for a reference would leave theirs idle."""
    import drjit as dr

    from .comparison import reference

    with _ONE_POINT_AT_A_TIME, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cluster.prepare_this_process(settings.variant, workers_per_host)
        shared = dr.thread_count()
        dr.set_thread_count(cluster.threads_per_task(workers_per_host, running))
        try:
            scene = load_point_scene(point, settings)
            reference(scene, **_reference_arguments(scene, settings),
                      cache=ReferenceCache(cache_dir, run=run, command=command))
        except Exception:  # noqa: BLE001 - the point's own task meets it and reports it
            pass
        finally:
            dr.set_thread_count(shared)


def _reference_arguments(scene, settings: Settings) -> dict:  # noqa: ANN001 - a Scene
    from .comparison import reference_arguments

    return reference_arguments(scene.spp if settings.spp is None else settings.spp,
                               settings.global_spp, settings.noise, settings.seed)


def _point_staging(out: Path) -> Path:
    """A point's staging folder, named for its process: a sweep removes those whose
    process is gone (:func:`phongkit.files.clear_stale_staging`), never a live one's."""
    folder = out / STAGING / f"{files.STAGING_PREFIX}point-{os.getpid()}-{uuid.uuid4().hex}"
    folder.mkdir(parents=True)
    return folder


def _ours(warning: warnings.WarningMessage) -> bool:
    """phongkit's warnings travel back to the client; libraries' deprecations do not."""
    return issubclass(warning.category, PhongkitWarning) or \
        Path(warning.filename).resolve().is_relative_to(Path(__file__).resolve().parent)


def load_point_scene(point: Point, settings: Settings) -> Scene:
    """The point's scene: its parameters set, res and spp as load_scene's overrides."""
    defaults = {k: v for k, v in point.params.items() if k not in SCENE_OVERRIDES}
    return load_scene(point.scene, res=point.params.get("res", settings.res),
                      spp=point.params.get("spp"), variant=settings.variant,
                      materials=settings.materials, **defaults)


def _identity(point: Point, settings: Settings) -> dict:
    """What makes a point's result: a finished point with the same identity is skipped."""
    from .exr import file_sha256

    return {"scene": point.scene, "scene_sha256": file_sha256(resolve_scene_path(point.scene)),
            "params": point.params, "settings": asdict(settings), "phongkit": __version__}


def _who_renders() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(),
            "worker": getattr(cluster.current_worker(), "address", None),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _publish(staging: Path, final: Path) -> None:
    """Rename the finished staging folder to the point's folder, replacing an old one.

    A crash between the two renames leaves no point folder: the point renders again."""
    final.parent.mkdir(parents=True, exist_ok=True)
    old = staging.with_name(staging.name + "-replaced")
    if final.exists():
        os.replace(final, old)
    os.replace(staging, final)
    shutil.rmtree(old, ignore_errors=True)


# ======================================================================
#  Resuming
# ======================================================================

def finished_metrics(out: Path, point: Point, settings: Settings) -> dict | None:
    """A previous run's metrics for this point, if it finished with the same identity."""
    folder = out / point.folder
    try:
        record = json.loads((folder / POINT_FILE).read_text(encoding="utf-8"))
        metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if record.get("point") != json.loads(json.dumps(_identity(point, settings))):
        return None
    if not isinstance(metrics, dict) or any(k not in metrics for k in REQUIRED_METRICS):
        return None
    if not all((folder / name).is_file() for name in metrics.get("files", {}).values()):
        return None
    return metrics


# ======================================================================
#  Rows and sweep.csv
# ======================================================================

def flatten_metrics(metrics: Mapping, prefix: str = "") -> dict:
    """Every scalar of a metrics dict under a dotted name; list items by their index."""
    flat: dict = {}
    items = metrics.items() if isinstance(metrics, Mapping) else enumerate(metrics)
    for key, value in items:
        name = f"{prefix}{key}"
        if isinstance(value, (Mapping, list, tuple)):
            flat.update(flatten_metrics(value, name + "."))
        else:
            flat[name] = value
    return flat


def make_row(point: Point, metrics: Mapping | None, error: str | None = None) -> dict:
    """The point's CSV row: where it is, its scene and parameters, then its metrics."""
    row = {"point": point.folder, "scene": point.label, **point.params}
    if metrics is not None:
        shown = {k: v for k, v in metrics.items() if k not in NOT_IN_ROWS}
        for key, value in flatten_metrics(shown).items():
            row.setdefault(key, value)  # a parameter keeps its column name
    if error is not None:
        row["error"] = error
    return row


def write_csv(path: Path, rows: Sequence[Mapping]) -> None:
    """All rows, the columns in order of first appearance; atomically replaced."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_value(v) for k, v in row.items()})
    files.atomic_write(path, buffer.getvalue())


def _csv_value(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else value


def _write_json(path: Path, data: object) -> None:
    files.atomic_write(path, json.dumps(data, indent=2) + "\n")


# ======================================================================
#  Progress: points done / total, rate, time left
# ======================================================================

class _Meter:
    """Feeds ``progress(stage, done, total)`` with the rate and an estimate of the time
    left, counted over the points rendered by this run (skipped ones are free)."""

    def __init__(self, progress: Progress, total: int, already_done: int) -> None:
        self.progress, self.total, self.done = progress, total, already_done
        self.rendered, self.start = 0, time.monotonic()

    def show(self) -> None:
        stage = "sweep"
        if self.rendered:
            rate = self.rendered / max(time.monotonic() - self.start, 1e-9)
            left = (self.total - self.done) / rate
            stage = f"sweep {60 * rate:.3g} points/min, ETA {_duration(left)}"
        self.progress(stage, self.done, self.total)

    def finished_one(self) -> None:
        self.done += 1
        self.rendered += 1
        self.show()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


# ======================================================================
#  The sweep
# ======================================================================

def sweep(scenes: str | Sequence[str], params: Mapping[str, Sequence | str] | None = None, *,
          spp: int | None = None, global_spp: int | None = None, noise: float | None = None,
          seed: int = 0, res: int | str | tuple[int, int] | None = None,
          variant: str | None = None, materials: str = "original",
          workers: int | None = None, scheduler: str | None = None,
          out_dir: str | os.PathLike = DEFAULT_OUT_DIR,
          cache: ReferenceCache | str | os.PathLike | None = None, pages: bool = True,
          progress: Progress | None = None, command: str | None = None,
          names: Mapping[str, str] | None = None) -> list[dict]:
    """Compare every scene at every combination of ``params``; returns the rows.

    Points that ``out_dir`` already holds, finished with the same settings, are not
    rendered again.

    Parameters
    ----------
    scenes
        A scene (bundled name or XML path) or several.
    params
        Maps a scene's ``<default>`` parameter (or ``res``/``spp``) to its values: a
        sequence, or a string as ``phongkit sweep --param`` takes it (``"0.2,0.5"``,
        ``"0.1:0.9:5"``).
    spp, global_spp, noise, seed, res, variant, materials
        The comparison's options, the same at every point (see
        :func:`phongkit.comparison.compare` and :func:`phongkit.scenes.load_scene`).
    workers
        Process workers of a local Dask cluster that run the points (default: one per
        core, at most one per point).
    scheduler
        Run the points on the cluster at ``tcp://HOST:PORT`` instead (not with
        ``workers``).
    out_dir
        The sweep's folder: a folder per point, ``sweep.csv`` and the index.
    cache
        A :class:`~phongkit.cache.ReferenceCache` or its folder, shared by all points;
        each distinct reference is rendered once (without a cache, in a private one
        removed at the end).
    pages
        ``False`` writes no report page per point.
    progress
        Called as points finish (:mod:`phongkit.progress`).
    command
        The command line that runs (or resumes) this sweep, as recorded (default: the
        ``phongkit sweep`` line of these arguments).
    names
        Maps the keywords to how the caller spells them in messages
        (:data:`CLI_NAMES`).

    Returns
    -------
    list[dict]
        One row per point: ``point`` (its folder), ``scene``, the parameters and every
        scalar of the point's metrics.json (or ``error``).

    Raises
    ------
    PhongkitError
        Bad arguments (checked before any point runs), or another sweep writing into
        ``out_dir``.
    SweepInterrupted
        On Ctrl-C, after closing the cluster, with the finished rows kept.
    """
    progress = progress or silent
    names = {**NAMES, **(names or {})}
    settings = Settings(spp=spp, global_spp=global_spp, noise=noise, seed=seed,
                        res=None if res is None else parse_resolution(res), variant=variant,
                        materials=materials)
    out = Path(out_dir).resolve()
    points, swept = _plan(scenes, params, settings, workers, scheduler, out, names)
    # (Not getattr(cache, "root"): a Path has a .root too, "/".)
    cache_root = cache.root if isinstance(cache, ReferenceCache) else cache
    command = command or _sweep_command(points, swept, settings, out, pages)
    run = uuid.uuid4().hex[:12]

    with _one_sweep_at_a_time(out, command):
        _check_other_grids(out, points)
        files.clear_stale_staging(out / STAGING)  # what killed runs left there

        # ---------------- what a previous run already finished ----------------
        results = _Results(points, out / "sweep.csv")
        results.pick_up_finished(out, points, settings)
        meter = _Meter(progress, len(points), len(results.metrics))
        meter.show()
        todo = [p for p in points if p.index not in results.metrics]

        # ---------------- the points left, on the cluster ----------------
        interrupted = False
        private = None
        try:
            if todo:
                if cache_root is None:  # still one render per reference
                    private = (out / STAGING
                               / f"{files.STAGING_PREFIX}references-{os.getpid()}-{run}")
                    private.mkdir(parents=True)
                cache_dir = str(Path(cache_root or private).resolve())
                with cluster.dask_client(workers=workers, scheduler=scheduler,
                                         n_points=len(todo)) as (client, workers_per_host):
                    _run_points(client, todo, settings, out, cache_dir, command,
                                workers_per_host, results, meter, run=run, page=pages)
        except KeyboardInterrupt as stop:  # the cluster is closed by now
            interrupted = stop
        finally:
            # (a local cluster's workers are closed by now: none of them writes there)
            _clear_staging(out, private, workers_closed=scheduler is None and bool(todo))
            # points that workers finished while the sweep was being stopped count too
            results.pick_up_finished(out, [p for p in todo if p.index not in results.errors],
                                     settings)
            results.write_csv()
            _write_index(out, points, swept, results, command, run)
    if interrupted:
        raise SweepInterrupted(results.rows(), len(points), out, signal=interrupted)
    return results.rows()


@contextmanager
def _one_sweep_at_a_time(out: Path, command: str) -> Iterator[None]:
    """Hold ``out/.sweep.lock`` (flock) while this sweep writes into ``out``; a second
    sweep into the same folder is refused with one line naming the first. The kernel
    releases the lock of a sweep that dies. A folder this sweep created and left empty
    (it stopped before the first point, e.g. no scheduler answered) is removed."""
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    if fcntl is None:
        yield
        return
    lock = out / LOCK_FILE
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 4096).decode("utf-8", "replace").strip() or "unknown"
            raise PhongkitError(f"another sweep is writing into {out} ({holder}); wait for "
                                "it to finish or choose another output folder with -o") \
                from None
        os.ftruncate(fd, 0)
        os.write(fd, (f"pid {os.getpid()} on {socket.gethostname()} since "
                      f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}: "
                      f"{command}").encode())
        yield
    finally:
        if created and os.listdir(out) == [LOCK_FILE]:
            lock.unlink()
            out.rmdir()
        os.close(fd)  # releases the lock


def _check_other_grids(out: Path, points: Sequence[Point]) -> None:
    """Refuse to rewrite a sweep.csv that lists points of another grid: this sweep's
    sweep.csv and index.html would drop them."""
    try:
        with (out / "sweep.csv").open(encoding="utf-8", newline="") as fh:
            listed = [row.get("point") for row in csv.DictReader(fh)]
    except (OSError, UnicodeDecodeError, csv.Error):
        return
    ours = {p.folder for p in points}
    others = [p for p in listed if p not in ours]
    if others:
        raise PhongkitError(f"{out}/sweep.csv lists {len(others)} point(s) of another grid "
                            f"(e.g. {others[0]}) that this sweep would drop; choose another "
                            "output folder with -o, or sweep a grid that includes them")


def _clear_staging(out: Path, private_cache: Path | None, *, workers_closed: bool) -> None:
    """Remove this sweep's private reference cache and the staging folders whose
    process is gone, or all of them once this sweep's own workers are closed (another
    sweep cannot be writing here: it holds the lock); then .staging itself if empty."""
    if private_cache is not None:
        shutil.rmtree(private_cache, ignore_errors=True)
    if workers_closed:
        shutil.rmtree(out / STAGING, ignore_errors=True)
    files.clear_stale_staging(out / STAGING)
    try:
        (out / STAGING).rmdir()
    except OSError:  # not there, or a live worker's point is still in it
        pass


class _Results:
    """What is known of each point so far (its metrics, or the error that stopped it) and
    its row; ``write_csv`` rewrites sweep.csv with every row, in grid order."""

    def __init__(self, points: Sequence[Point], csv_path: Path) -> None:
        self.points, self.csv_path = points, csv_path
        self.metrics: dict[int, dict] = {}
        self.errors: dict[int, str] = {}
        self._rows: dict[int, dict] = {}

    def finished(self, point: Point, metrics: dict) -> None:
        self.metrics[point.index] = metrics
        self._rows[point.index] = make_row(point, metrics)

    def failed(self, point: Point, error: str) -> None:
        self.errors[point.index] = error
        self._rows[point.index] = make_row(point, None, error)

    def pick_up_finished(self, out: Path, points: Sequence[Point], settings: Settings) -> None:
        for point in points:
            if point.index not in self.metrics:
                found = finished_metrics(out, point, settings)
                if found is not None:
                    self.finished(point, found)

    def rows(self) -> list[dict]:
        return [self._rows[p.index] for p in self.points if p.index in self._rows]

    def write_csv(self) -> None:
        if self._rows:
            write_csv(self.csv_path, self.rows())


def _plan(scenes: str | Sequence[str], params: Mapping[str, Sequence | str] | None,
          settings: Settings, workers: int | None, scheduler: str | None, out: Path,
          names: Mapping[str, str]) -> tuple[list[Point], list[str]]:
    """Every check that needs no render: the grid, the options, the folder, the names."""
    scene_list = [scenes] if isinstance(scenes, (str, os.PathLike)) else list(scenes)
    if not scene_list:
        raise PhongkitError("give at least one scene to sweep")
    scene_list = [str(s) for s in scene_list]
    grid = {name: _values(name, values) for name, values in (params or {}).items()}
    arguments.check_comparison(spp=settings.spp, global_spp=settings.global_spp,
                              noise=settings.noise, names=names)
    arguments.check_seed(settings.seed, names["seed"])
    _check_override_values(grid, settings)
    if workers is not None:
        arguments.check_spp(workers, names["workers"])  # (a positive integer, as spp)
        if scheduler is not None:
            raise InvalidValueError(
                f"{names['workers']} sizes the local cluster; with {names['scheduler']} the "
                f"cluster's own workers run the points: drop {names['workers']}")
    if scheduler is not None:
        cluster.check_scheduler_address(scheduler)
    files.check_output_tree(out)
    points = plan_points(scene_list, grid)
    _check_scene_parameters(points, settings)
    return points, list(grid)


def _values(name: str, values: Sequence | str) -> list:
    if not _NAME.fullmatch(str(name)):
        raise PhongkitError(f"parameter name {name!r} is not a name; {_PARAM_HELP}")
    if isinstance(values, str):
        values = parse_values(name, values)
    elif not isinstance(values, (Sequence, np.ndarray)):
        values = [values]
    values = [v.item() if isinstance(v, np.generic) else v for v in values]
    if not values:
        raise PhongkitError(f"parameter {name} has no values; {_PARAM_HELP}")
    if len(set(map(repr, values))) != len(values):
        raise PhongkitError(f"parameter {name} repeats a value ({values}); give each once")
    return values


def _check_scene_parameters(points: Sequence[Point], settings: Settings) -> None:
    """Load each scene with each value of each parameter once: unknown names, values the
    file cannot take and files that do not load fail here, before any render (load_scene
    names the <default>s there are). The points loaded are those that differ from their
    scene's first point in one parameter at most: one per value in a cartesian grid."""
    first_of: dict[str, Point] = {}
    for point in points:
        first = first_of.setdefault(point.scene, point)
        if sum(point.params[k] != first.params[k] for k in point.params) <= 1:
            try:
                load_point_scene(point, settings)
            except PhongkitError as e:
                where = ", ".join(f"{k}={v}" for k, v in point.params.items())
                raise PhongkitError(f"{e} (at {where or 'its defaults'}); fix the --param "
                                    "values or the scene") from None


def _run_points(client: Client, todo: Sequence[Point], settings: Settings, out: Path,
                cache_dir: str, command: str, workers_per_host: dict[str, int],
                results: _Results, meter: _Meter, *, run: str, page: bool) -> None:
    """Render the references the points need (each distinct one once, on the cores of
    the workers that wait for it); then each point's local side once its reference is
    done, and its comparison once that is; collect the results as they come."""
    from distributed import wait

    futures = []
    try:
        after = _submit_references(client, todo, settings, cache_dir, command,
                                   workers_per_host, run, futures)
        references = list(dict.fromkeys(after.values()))
        waiting_for = {r: [p for p in todo if after.get(p.index) is r] for r in references}
        local_sides = collections.deque(p for p in todo if p.index not in after)
        comparisons: collections.deque = collections.deque()  # (point, its local side)
        task_of: dict = {}
        pending = set(references)
        start = time.monotonic()
        while pending or local_sides or comparisons:
            # No more tasks at once than the workers have threads, so that each goes to
            # a free worker (Dask would hand a waiting one to a busy worker, and another
            # could sit idle at the end): local sides first, then comparisons.
            while (local_sides or comparisons) and len(pending) < _threads(client):
                if local_sides:
                    point, stage = local_sides.popleft(), LOCAL_SIDE
                    future = client.submit(
                        render_point_local, point, settings, str(out), workers_per_host,
                        pure=False, key=f"phongkit-local-{point.folder}-{uuid.uuid4().hex}")
                else:
                    (point, handed), stage = comparisons.popleft(), COMPARISON
                    future = client.submit(
                        run_point, point, settings, str(out), cache_dir, command,
                        workers_per_host, run=run, page=page, local_side=handed,
                        pure=False, key=f"phongkit-{point.folder}-{uuid.uuid4().hex}")
                task_of[future] = (point, stage)
                futures.append(future)
                pending.add(future)
            if waiting_for:  # (no point finishes before its reference)
                meter.progress(f"sweep: rendering {len(waiting_for)} of {len(references)} "
                               f"reference(s) first, {_duration(time.monotonic() - start)}",
                               meter.done, meter.total)
            try:
                done = wait(pending, timeout=REFERENCE_PROGRESS_S,
                            return_when="FIRST_COMPLETED").done
            except TimeoutError:
                done = set()
            for future in done:
                pending.discard(future)
                if future in waiting_for:
                    local_sides.extend(waiting_for.pop(future))
                    continue
                point, stage = task_of.pop(future)
                if stage == LOCAL_SIDE:
                    comparisons.append((point, _handed_over(future)))
                else:
                    _record(point, future, results, meter)
    finally:
        client.cancel(futures)


def _handed_over(local_side: object) -> str | None:
    """The file a finished local-side task left, or None (its comparison renders it)."""
    try:
        return local_side.result()
    except Exception:  # noqa: BLE001 - the comparison meets the problem itself and reports it
        return None


def _threads(client: Client) -> int:
    """How many tasks the cluster's workers run at once (at least one)."""
    return max(1, sum(client.nthreads().values()))


def _record(point: Point, future: object, results: _Results, meter: _Meter) -> None:
    """A finished comparison task's row, its warnings raised here."""
    from distributed.scheduler import KilledWorker

    try:
        result = future.result()
    except KilledWorker as e:  # Dask retried it on other workers, and they died too
        result = {"error": f"the worker died each time it rendered this point ({e})",
                  "warnings": []}
    for message in result["warnings"]:
        warnings.warn(f"{point.folder}: {message}", PhongkitWarning, stacklevel=3)
    if "metrics" in result:
        results.finished(point, result["metrics"])
    else:
        results.failed(point, result["error"])
    results.write_csv()
    meter.finished_one()


def _submit_references(client: Client, todo: Sequence[Point], settings: Settings,
                       cache_dir: str, command: str, workers_per_host: Mapping[str, int],
                       run: str, futures: list) -> dict:
    """Ask which references the points need and the cache lacks, submit one render of
    each (``futures`` collects the tasks, to cancel); returns point index -> the future
    its point waits for."""
    asked = [client.submit(reference_of_point, p, settings, cache_dir, workers_per_host,
                           key=f"phongkit-reference-key-{uuid.uuid4().hex}", pure=False)
             for p in todo]
    futures += asked
    needs: dict[str, list[Point]] = {}
    for point, future in zip(todo, asked):
        try:
            key = future.result()
        except Exception:  # noqa: BLE001 - the point's own task reports what went wrong
            key = None
        if key is not None:
            needs.setdefault(key, []).append(point)
    after = {}
    for key, points in needs.items():
        render = client.submit(render_point_reference, points[0], settings, cache_dir,
                               command, workers_per_host, run=run, running=len(needs),
                               key=f"phongkit-reference-{key[:16]}-{uuid.uuid4().hex}",
                               pure=False)
        futures.append(render)
        after.update({p.index: render for p in points})
    return after


def _write_index(out: Path, points: Sequence[Point], names: Sequence[str],
                 results: _Results, command: str, run: str) -> None:
    from .report.sweep_index import write_sweep_index

    finished = [{"folder": p.folder, "scene": p.label, "params": p.params,
                 "metrics": results.metrics.get(p.index), "error": results.errors.get(p.index),
                 "page": (out / p.folder / "index.html").is_file()}
                for p in points if p.index in results.metrics or p.index in results.errors]
    if finished:
        write_sweep_index(out, finished, params=names, total=len(points), command=command,
                          run=run)


def _sweep_command(points: Sequence[Point], names: Sequence[str], settings: Settings,
                   out: Path, pages: bool = True) -> str:
    """The ``phongkit sweep`` command line that runs (or resumes) this sweep."""
    scenes = list(dict.fromkeys(p.scene for p in points))
    grid = [f"{name}={','.join(map(str, dict.fromkeys(p.params[name] for p in points)))}"
            for name in names]
    return command_line("sweep", scenes, {
        "param": grid, "o": out,
        "res": None if settings.res is None else "{}x{}".format(*settings.res),
        "spp": settings.spp, "global_spp": settings.global_spp, "noise": settings.noise,
        "variant": settings.variant, "seed": settings.seed or None,
        "materials": None if settings.materials == "original" else settings.materials,
        "no_pages": not pages})
