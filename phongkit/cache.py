"""A checksummed on-disk cache of path-traced references (mean + variance EXRs).

Keys hash everything that changes a reference: the scene's content hash (XML,
meshes, textures, overrides), technique, spp per pass, passes or noise target,
seed, resolution, variant and the versions of phongkit, Mitsuba and Dr.Jit.
Each entry is ``KEY.exr`` (RGB = mean, AOV layers) plus ``KEY.sha256``;
an entry whose checksum does not match is reported and rendered again.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path

import numpy as np

from .errors import ExrFileError, PhongkitError
from .exr import ExrImage, file_sha256, read_exr, write_exr


class PhongkitWarning(UserWarning):
    """Something a user should know, which does not stop the work."""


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
        """A stable hash of the parts (JSON-serialisable values)."""
        import drjit
        import mitsuba

        from . import __version__

        versions = {"phongkit": __version__, "mitsuba": mitsuba.__version__,
                    "drjit": drjit.__version__}
        text = json.dumps({**parts, "versions": versions}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def _paths(self, key: str) -> tuple[Path, Path]:
        return self.root / f"{key}.exr", self.root / f"{key}.sha256"

    def load(self, key: str, *, resolution: tuple[int, int] | None = None
             ) -> ExrImage | None:
        """A cached reference (its image, AOV layers and attributes), or None."""
        exr, checksum = self._paths(key)
        if not exr.exists():
            self.misses += 1
            return None
        try:
            expected = checksum.read_text().strip()
            if file_sha256(exr) != expected:
                raise ExrFileError(f"checksum mismatch for {exr}")
            image = read_exr(exr)
            if resolution is not None and image.shape != (resolution[1], resolution[0]):
                raise ExrFileError(f"it is {image.shape[1]}x{image.shape[0]}, not "
                                   f"{resolution[0]}x{resolution[1]}")
        except (OSError, ExrFileError) as e:
            warnings.warn(f"cache entry {exr.name} is corrupt ({e}); rendering it again",
                          PhongkitWarning, stacklevel=2)
            for path in (exr, checksum):
                path.unlink(missing_ok=True)
            self.misses += 1
            return None
        self.hits += 1
        return image

    def store(self, key: str, rgb: np.ndarray, aovs: dict[str, np.ndarray],
              attributes: dict) -> None:
        """Cache a reference: its image, any AOV layers and its attributes."""
        exr, checksum = self._paths(key)
        write_exr(exr, rgb, aovs=aovs, attributes=attributes)
        tmp = checksum.with_suffix(".sha256.tmp")
        tmp.write_text(file_sha256(exr) + "\n")
        os.replace(tmp, checksum)
