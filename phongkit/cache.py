"""A checksummed on-disk cache of path-traced references (an EXR per entry).

Keys hash everything a reference depends on and nothing else: the scene without its
integrator (:func:`phongkit.scenes.reference_hash`: the parsed shapes, BSDFs, emitters,
sensors and films, the files they read, their loaded parameters), the sensor, the
reference's own recipe (technique, spp or noise target, seed, filter, resolution, variant,
:data:`phongkit.comparison.REFERENCE_RECIPE`) and the versions of phongkit, Mitsuba and
Dr.Jit. The local model's settings (``ambient``, ``form``, ``Ia_KEY``...) are not in it: a
sweep over them renders its reference once. Each entry is ``KEY.exr`` (RGB plus any named
AOV layers, e.g. ``variance``; its header says which run made it, ``made_by``, and holds
the reference's light_paths vs path check, :func:`phongkit.comparison.reference`) and
``KEY.sha256`` beside it (``sha256sum -c`` format, :mod:`phongkit.files`). An entry whose
checksum does not match, that cannot be read, or whose resolution is not the one asked
for is reported with a warning and rendered again.

Processes that need the same missing entry at once render it once: :meth:`~ReferenceCache.claim`
holds an exclusive lock on ``KEY.lock`` (``flock``) while one looks up and renders, and the
others wait for it, then find the entry (sweep workers, two ``phongkit compare`` runs).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shlex
import socket
import sys
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import numpy as np

from .errors import ExrFileError, PhongkitError, PhongkitWarning
from .exr import ExrImage, read_exr, write_exr
from .files import checksum_path, file_sha256, read_checksum, write_checksum

try:
    import fcntl
except ImportError:  # not POSIX: no locks, two runs may both render a missing entry
    fcntl = None

__all__ = ["PhongkitWarning", "ReferenceCache", "default_cache_dir", "this_run"]

#: The EXR header attribute that records which run made an entry (JSON text).
MADE_BY = "made_by"
#: This process's run id, unless the caller names the run (a sweep names its own).
RUN_ID = uuid.uuid4().hex[:12]


def this_run(command: str | None = None, run: str | None = None) -> dict:
    """Who renders now: the run's id, the command line, the host, the process and the
    time (UTC); what an entry made now records as ``made_by``."""
    if command is None:
        command = shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else ""
    return {"run": run or RUN_ID, "command": command, "host": socket.gethostname(),
            "pid": os.getpid(), "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "phongkit"


class ReferenceCache:
    """Path-traced references on disk; ``hits`` and ``misses`` count look-ups.

    ``run`` and ``command`` name the run that stores entries (recorded as ``made_by``;
    default: this process and its command line).
    """

    def __init__(self, root: str | os.PathLike | None = None, *, run: str | None = None,
                 command: str | None = None) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()
        self.run, self.command = run, command
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise PhongkitError(f"cannot create the cache folder {self.root} ({e.strerror}); "
                                "pass --cache-dir DIR or --no-cache") from None
        if not self.root.is_dir() or not os.access(self.root, os.W_OK):
            raise PhongkitError(f"the cache folder {self.root} is not a writable folder; "
                                "pass --cache-dir DIR or --no-cache")
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(**parts: object) -> str:
        """A stable hash of the parts (JSON-serialisable values) and the versions."""
        import drjit
        import mitsuba

        from . import __version__

        versions = {"phongkit": __version__, "mitsuba": mitsuba.__version__,
                    "drjit": drjit.__version__}
        text = json.dumps({**parts, "versions": versions}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def path(self, key: str) -> Path:
        """The entry's EXR (its checksum is :func:`phongkit.files.checksum_path` of it)."""
        return self.root / f"{key}.exr"

    def load(self, key: str, *, resolution: tuple[int, int]) -> ExrImage | None:
        """The cached reference (RGB, AOVs, attributes) of ``key``, or None on a miss.

        ``resolution`` (W, H) is what the caller renders: an entry of another size is a
        miss with a warning, as is a corrupt one; either is removed.
        """
        exr = self.path(key)
        if not exr.exists():
            self.misses += 1
            return None
        try:
            if read_checksum(exr) != file_sha256(exr):
                raise ExrFileError(f"checksum mismatch for {exr}")
            image = read_exr(exr)
        except (OSError, ExrFileError) as e:
            return self._discard(exr, f"cache entry {exr.name} is corrupt ({e}); "
                                      "rendering it again")
        width, height = (int(v) for v in resolution)
        if image.shape != (height, width):
            return self._discard(exr, f"cache entry {exr.name} is {image.shape[1]}x"
                                      f"{image.shape[0]}, not the {width}x{height} asked "
                                      "for; rendering it again")
        self.hits += 1
        return image

    def _discard(self, exr: Path, message: str) -> None:
        warnings.warn(message, PhongkitWarning, stacklevel=3)
        for path in (exr, checksum_path(exr)):
            path.unlink(missing_ok=True)
        self.misses += 1
        return None

    def store(self, key: str, rgb: np.ndarray, aovs: Mapping[str, np.ndarray],
              attributes: Mapping[str, object], made_by: Mapping | None = None) -> Path:
        """Write an entry: ``rgb`` with any named ``aovs`` layers, then its checksum.
        ``made_by`` (default :meth:`made_now`) is recorded in its header."""
        record = dict(made_by) if made_by is not None else self.made_now()
        exr = write_exr(self.path(key), rgb, aovs=dict(aovs),
                        attributes={**attributes, MADE_BY: json.dumps(record)})
        write_checksum(exr)
        return exr

    def made_now(self) -> dict:
        """``made_by`` of an entry this run makes now."""
        return this_run(self.command, self.run)

    @staticmethod
    def made_by(entry: ExrImage) -> dict | None:
        """The run that made a loaded entry, or None for an entry older than the record."""
        try:
            return json.loads(str(entry.attributes[MADE_BY]))
        except (KeyError, ValueError):
            return None

    @contextlib.contextmanager
    def claim(self, key: str, waiting: Callable[[], None] | None = None) -> Iterator[None]:
        """Hold ``key`` for this process: another process (or thread) claiming it waits
        until this one is done, then finds the entry this one stored.

        ``waiting`` is called once when another run holds the key. The lock file
        ``KEY.lock`` is removed by its holder; a waiter that acquires a removed one takes
        the new one instead. A crashed holder's lock is released by the kernel.
        """
        if fcntl is None:
            yield
            return
        lock = self.root / f"{key}.lock"
        told = False
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if waiting is not None and not told:
                    waiting()
                    told = True
                fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # its holder removed it while this one waited: take the new one
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                lock.unlink()
            os.close(fd)
