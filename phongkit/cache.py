"""A checksummed on-disk cache of path-traced references (an EXR per entry).

Keys hash everything that changes a reference: the scene's content hash (every file
Mitsuba read and the loaded scene's parameters, see :func:`phongkit.scenes.load_scene`),
technique, spp per pass, passes or noise target, seed, resolution, variant and the
versions of phongkit, Mitsuba and Dr.Jit. Each entry is ``KEY.exr`` (RGB plus any named
AOV layers, e.g. ``variance``) and ``KEY.sha256`` beside it (``sha256sum -c`` format,
:mod:`phongkit.files`). An entry whose checksum does not match, that cannot be read, or
whose resolution is not the one asked for is reported with a warning and rendered again.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .errors import ExrFileError, PhongkitError, PhongkitWarning
from .exr import ExrImage, read_exr, write_exr
from .files import checksum_path, file_sha256, read_checksum, write_checksum

__all__ = ["PhongkitWarning", "ReferenceCache", "default_cache_dir"]


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "phongkit"


class ReferenceCache:
    """Path-traced references on disk; ``hits`` and ``misses`` count look-ups."""

    def __init__(self, root: str | os.PathLike | None = None) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()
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
              attributes: Mapping[str, object]) -> Path:
        """Write an entry: ``rgb`` with any named ``aovs`` layers, then its checksum."""
        exr = write_exr(self.path(key), rgb, aovs=dict(aovs), attributes=dict(attributes))
        write_checksum(exr)
        return exr
