"""OpenEXR reading and writing for phongkit images (numpy only; no renderer needed).

File layout (docs/design.md 4.3):

- pixels are 32-bit float, ZIP (lossless) compression, scanline storage;
- the image is the channels ``R``, ``G``, ``B``;
- an HxWx3 AOV ``name`` is written as ``name.R``, ``name.G``, ``name.B`` and an HxW AOV
  as ``name.Y`` (the layer convention tev, OpenImageIO and Nuke understand);
- provenance goes into header attributes prefixed ``phongkit:`` (``phongkit:version`` is
  always written); floats are stored as EXR ``double`` attributes, so they round-trip
  exactly, ints as 32-bit ``int``, strings as ``string``.

Writes are atomic (:func:`phongkit.files.atomic_write`): the file is written under a
temporary name in the destination directory and renamed over the destination, so an
interrupted write (an error, a full disk, Ctrl-C) leaves the destination as it was and no
partial file behind; a destination that is a FIFO, a device or a folder is refused.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import pathlib
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Union

import numpy as np
import OpenEXR

from phongkit.errors import (
    ExrFileError,
    ImageMismatchError,
    PhongkitError,
    check_same_shape,
)
from phongkit.errors import describe_shape as _describe_shape
from phongkit.files import atomic_write, file_sha256

__all__ = [
    "ATTRIBUTE_PREFIX",
    "ExrImage",
    "check_same_channels",
    "check_same_shape",
    "file_sha256",
    "read_exr",
    "write_exr",
]

PathLike = Union[str, os.PathLike]
AttributeValue = Union[str, int, float]

#: Prefix of every header attribute phongkit writes; :func:`read_exr` strips it.
ATTRIBUTE_PREFIX = "phongkit:"

_RGB = ("R", "G", "B")
_GRAY = "Y"
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


@dataclass
class ExrImage:
    """An EXR file's contents as phongkit uses them.

    Attributes:
        rgb: float32 array HxWx3 (a gray ``Y``-only file is replicated into 3 channels).
        aovs: extra layers, name -> float32 HxWx3 (layer with R, G, B) or HxW (``name.Y``
            or any other single channel, keyed by its full channel name, e.g. ``"A"``).
        attributes: the ``phongkit:`` header attributes with the prefix stripped.
        path: the file that was read.
        channels: every channel name in the file, sorted (``rgb`` may be a copy of ``Y``:
            this says what the file really holds).
    """

    rgb: np.ndarray
    aovs: dict[str, np.ndarray] = field(default_factory=dict)
    attributes: dict[str, object] = field(default_factory=dict)
    path: pathlib.Path | None = None
    channels: tuple[str, ...] = ()

    @property
    def base_channels(self) -> tuple[str, ...]:
        """The channels of the image itself (no layer prefix): ``R, G, B``, ``Y``, ``A``..."""
        return tuple(c for c in self.channels if "." not in c)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) in pixels."""
        return self.rgb.shape[0], self.rgb.shape[1]


# --------------------------------------------------------------------------- shapes


def check_same_channels(a: ExrImage, b: ExrImage,
                        names: tuple[str, str] = ("actual", "reference")) -> None:
    """Raise :class:`ImageMismatchError` unless both files hold the same image channels
    (a gray ``Y`` image is not an RGB one; one with alpha is not one without)."""
    if a.base_channels != b.base_channels:
        raise ImageMismatchError(
            f"channel mismatch: {names[0]} has {', '.join(a.base_channels) or 'none'} but "
            f"{names[1]} has {', '.join(b.base_channels) or 'none'}; compare images with "
            "the same channels")


def _as_float32_image(value: object, what: str, *, rgb: bool) -> np.ndarray:
    """Validate an HxWx3 (``rgb=True``) or HxW/HxWx3 image and return it float32 C-order.

    OpenEXR writes non-contiguous arrays wrongly without any error, hence the copy.
    """
    try:
        arr = np.asarray(value)
    except Exception as exc:  # e.g. ragged nested lists
        raise PhongkitError(f"{what} is not an array: {exc}") from None
    if arr.dtype.kind not in "biuf":
        raise PhongkitError(f"{what} must hold real numbers, got dtype {arr.dtype}")
    ok_rank = arr.ndim == 3 and arr.shape[2] == 3
    if not rgb:
        ok_rank = ok_rank or arr.ndim == 2
    if not ok_rank:
        expected = "HxWx3" if rgb else "HxWx3 or HxW"
        raise PhongkitError(f"{what} must be an {expected} array, got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise PhongkitError(f"{what} is empty (shape {arr.shape}); an image needs pixels")
    return np.ascontiguousarray(arr, dtype=np.float32)


# ----------------------------------------------------------------------- attributes


def _phongkit_version() -> str:
    """``phongkit.__version__`` if the package defines it, else the installed version."""
    import phongkit  # deferred: phongkit/__init__ may import this module

    version = getattr(phongkit, "__version__", None)
    if version:
        return str(version)
    try:
        return importlib.metadata.version("phongkit")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _encode_attributes(attributes: Mapping[str, AttributeValue] | None) -> dict[str, object]:
    """User attributes -> OpenEXR header entries, prefixed, with ``version`` added.

    Floats become 1-element float64 arrays, which OpenEXR stores as ``double``
    attributes (a plain Python float would be stored as a 32-bit ``float``).
    """
    header: dict[str, object] = {}
    for key, value in dict(attributes or {}).items():
        if not isinstance(key, str) or not key or key == ATTRIBUTE_PREFIX:
            raise PhongkitError(f"EXR attribute names must be non-empty strings, got {key!r}")
        name = key if key.startswith(ATTRIBUTE_PREFIX) else ATTRIBUTE_PREFIX + key
        if isinstance(value, (bool, np.bool_)):
            raise PhongkitError(
                f"EXR attribute {key!r} is a bool; store it as an int (0/1) or a string"
            )
        if isinstance(value, str):
            header[name] = value
        elif isinstance(value, (int, np.integer)):
            if not _INT32_MIN <= int(value) <= _INT32_MAX:
                raise PhongkitError(
                    f"EXR attribute {key!r} = {value} does not fit a 32-bit int; "
                    "store it as a string"
                )
            header[name] = int(value)
        elif isinstance(value, (float, np.floating)):
            header[name] = np.array([value], dtype=np.float64)
        else:
            raise PhongkitError(
                f"EXR attribute {key!r} has unsupported type {type(value).__name__}; "
                "use str, int or float"
            )
    # Always the version of the phongkit that wrote the file (overrides a copied one).
    header[ATTRIBUTE_PREFIX + "version"] = _phongkit_version()
    return header


def _decode_attribute(value: object) -> object:
    """Header value -> plain Python value (the inverse of :func:`_encode_attributes`)."""
    if isinstance(value, np.ndarray):
        if value.size == 1:
            return value.reshape(()).item()
        return value.tolist()
    return value


# ---------------------------------------------------------------------------- write


def _use_every_core() -> None:
    """OpenEXR (de)compresses line blocks on its own thread pool, which is empty unless
    asked for: the 57-layer global.exr of a comparison writes in half the time on 2."""
    if OpenEXR.global_thread_count() == 0:
        cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                 else os.cpu_count() or 1)
        OpenEXR.set_global_thread_count(cores)


def _write_exr_file(header: dict[str, object], channels: dict[str, np.ndarray], path: str) -> None:
    """Encode and write one single-part EXR (a seam the tests use to interrupt a write)."""
    _use_every_core()
    OpenEXR.File(header, channels).write(path)


def _cannot_write(path: pathlib.Path, reason: str) -> PhongkitError:
    return PhongkitError(
        f"cannot write {path}: {reason}; choose an output path in a writable directory"
    )


def write_exr(
    path: PathLike,
    rgb: np.ndarray,
    *,
    aovs: Mapping[str, np.ndarray] | None = None,
    attributes: Mapping[str, AttributeValue] | None = None,
) -> pathlib.Path:
    """Write ``rgb`` (HxWx3) and optional AOVs to ``path`` as a float32, ZIP-compressed EXR.

    Args:
        path: destination; parent directories are created.
        rgb: HxWx3 linear RGB, written as channels ``R``, ``G``, ``B``.
        aovs: name -> HxWx3 (channels ``name.R/G/B``) or HxW (channel ``name.Y``); same HxW
            as ``rgb``.
        attributes: header attributes (str, int within 32 bits, or float), stored under
            ``phongkit:<key>``; ``phongkit:version`` is always set to the writing phongkit.

    Returns:
        ``path`` as a :class:`pathlib.Path`.

    Raises:
        PhongkitError: bad shapes, names or attribute types, or the destination cannot be
            written (the message names the path). Nothing is left behind on failure,
            including on ``KeyboardInterrupt``.
    """
    dest = pathlib.Path(path)
    image = _as_float32_image(rgb, "rgb", rgb=True)
    channels = {name: image[:, :, i].copy() for i, name in enumerate(_RGB)}
    for name, aov in dict(aovs or {}).items():
        if not isinstance(name, str) or not name or name.startswith(".") or name.endswith("."):
            raise PhongkitError(f"AOV names must be non-empty strings like 'diffuse', got {name!r}")
        arr = _as_float32_image(aov, f"AOV {name!r}", rgb=False)
        if arr.shape[:2] != image.shape[:2]:
            raise ImageMismatchError(
                f"AOV {name!r} is {_describe_shape(arr.shape)} but rgb is "
                f"{_describe_shape(image.shape)}; AOVs must have the image's resolution"
            )
        if arr.ndim == 3:
            channels.update({f"{name}.{c}": arr[:, :, i].copy() for i, c in enumerate(_RGB)})
        else:
            channels[f"{name}.{_GRAY}"] = arr
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        **_encode_attributes(attributes),
    }

    try:
        return atomic_write(dest, lambda tmp: _write_exr_file(header, channels, str(tmp)))
    except RuntimeError as exc:  # OpenEXR's encoder / I/O errors
        detail = str(exc).splitlines()[0] if str(exc) else "OpenEXR write error"
        raise _cannot_write(dest, detail) from None


# ----------------------------------------------------------------------------- read


def _group_channels(
    pixels: dict[str, np.ndarray], path: pathlib.Path
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Split flat channels into the image and AOV layers (see :class:`ExrImage`)."""
    layers: dict[str, dict[str, np.ndarray]] = {}
    for name, arr in pixels.items():
        layer, _, suffix = name.rpartition(".")
        layers.setdefault(layer, {})[suffix] = arr

    def take(chans: dict[str, np.ndarray]) -> np.ndarray | None:
        if all(c in chans for c in _RGB):
            return np.stack([chans.pop(c) for c in _RGB], axis=-1)
        if _GRAY in chans:
            return chans.pop(_GRAY)
        return None

    top = layers.pop("", {})
    found = ", ".join(sorted(pixels)) or "none"
    rgb = take(top)
    if rgb is None:
        raise ExrFileError(f"{path}: has no R, G, B (or Y) channels (found: {found})")
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[:, :, None], 3, axis=2)
    aovs: dict[str, np.ndarray] = dict(top)  # leftover top-level channels, e.g. "A"
    for layer, chans in layers.items():
        grouped = take(chans)
        if grouped is not None:
            aovs[layer] = grouped
        aovs.update({f"{layer}.{suffix}": arr for suffix, arr in chans.items()})
    return np.ascontiguousarray(rgb), aovs


@contextlib.contextmanager
def _native_output_silenced() -> Iterator[None]:
    """Send the C library's writes to fds 1 and 2 to /dev/null for a moment."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def read_exr(path: PathLike) -> ExrImage:
    """Read an EXR written by :func:`write_exr` (or any scanline/tiled RGB or Y EXR).

    Channels of any pixel type come back as float32. Only the first part of a
    multi-part file is read.

    Raises:
        ExrFileError: the file is missing, not an EXR, truncated or corrupt, or has no
            R, G, B (or Y) channels; the one-line message names the file.
    """
    src = pathlib.Path(path)
    if not src.exists():
        raise ExrFileError(f"{src}: no such file")
    if src.is_dir():
        raise ExrFileError(f"{src}: is a folder, not a regular file")
    if not src.is_file():
        raise ExrFileError(f"{src}: is not a regular file")
    if not OpenEXR.isOpenExrFile(str(src)):
        raise ExrFileError(f"{src}: not an OpenEXR file (bad magic number)")
    try:
        with _native_output_silenced():  # OpenEXR prints its own lines on corrupt files
            _use_every_core()
            exr = OpenEXR.File(str(src), separate_channels=True)
        if len(exr.parts) == 0:  # what OpenEXR makes of a truncated file
            raise ExrFileError(f"{src}: truncated or corrupt EXR (no readable image part)")
        header = exr.header()
        pixels: dict[str, np.ndarray] = {}
        for name, channel in exr.channels().items():
            if channel.pixels is None:
                raise ExrFileError(f"{src}: truncated or corrupt EXR (channel {name!r} unreadable)")
            pixels[name] = np.ascontiguousarray(channel.pixels, dtype=np.float32)
    except ExrFileError:
        raise
    except Exception as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ExrFileError(f"{src}: cannot read EXR, truncated or corrupt ({detail})") from None
    shapes = {arr.shape for arr in pixels.values()}
    if len(shapes) > 1:
        raise ExrFileError(f"{src}: channels have different sizes (subsampled channels?)")
    rgb, aovs = _group_channels(pixels, src)
    attributes = {
        key[len(ATTRIBUTE_PREFIX) :]: _decode_attribute(value)
        for key, value in header.items()
        if key.startswith(ATTRIBUTE_PREFIX)
    }
    return ExrImage(rgb=rgb, aovs=aovs, attributes=attributes, path=src,
                    channels=tuple(sorted(pixels)))
