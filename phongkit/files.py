"""Writing files without destroying anything: one atomic writer, one checksum format,
staged folders.

Every file phongkit writes goes through :func:`atomic_write`: the bytes go to a temporary
name beside the destination, are flushed to disk and renamed over it, so an error, a full
disk, Ctrl-C or SIGTERM leaves the destination as it was. A destination that exists and is
not a regular file (a folder, a FIFO, a device, a socket) is refused, never replaced.

A tree of files (a comparison's EXRs and metrics.json, a report page and its pictures) is
written into a hidden staging folder inside its destination with :func:`staged_folder`
and moved into place only once all of it exists; staging folders that an interrupted or
killed run left behind are removed the next time a run writes there.

Checksums are ``NAME.sha256`` beside ``NAME.exr`` in ``sha256sum -c`` format
(``<hex>  <file name>``), for the reference cache and the pytest plugin alike.

Standard library only: the pytest plugin and ``phongkit diff`` use it without a renderer.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import stat
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Union

from . import interrupts
from .errors import PhongkitError

__all__ = [
    "CHECKSUM_SUFFIX",
    "STAGING_PREFIX",
    "atomic_write",
    "check_file_target",
    "check_output_tree",
    "checksum_path",
    "clear_stale_staging",
    "file_sha256",
    "read_checksum",
    "staged_folder",
    "write_checksum",
]

PathLike = Union[str, os.PathLike]
#: What :func:`atomic_write` writes: bytes, text (UTF-8), or a function that writes the
#: file at the path it is given (for libraries that only write to a file name, e.g. OpenEXR).
Content = Union[bytes, str, Callable[[Path], None]]

CHECKSUM_SUFFIX = ".sha256"
#: Staging folders are ``.phongkit-<pid>-<random>``: the pid says whether their run is alive.
STAGING_PREFIX = ".phongkit-"
_STAGING_NAME = re.compile(rf"^{re.escape(STAGING_PREFIX)}(?:[a-z]+-)?(\d+)-[0-9a-f]+$")
_CHECKSUM_LINE = re.compile(r"^([0-9a-fA-F]{64}) [ *](.+)$")


# --------------------------------------------------------------------------- targets


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_file_target(path: PathLike) -> None:
    """Refuse a destination that exists and is not a regular file.

    Symbolic links are followed: a link to ``/dev/null`` is a device. A destination that
    does not exist yet is fine (its folders are checked when they are created).
    """
    dest = Path(path)
    try:
        mode = os.stat(dest).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError as exc:
        raise _cannot_write(dest, exc.strerror or str(exc)) from None
    if not stat.S_ISREG(mode):
        raise PhongkitError(f"cannot write {dest}: it is {_kind(mode)}, which phongkit never "
                            "replaces; give the path of a regular file")


def _cannot_write(dest: Path, reason: str) -> PhongkitError:
    return PhongkitError(f"cannot write {dest}: {reason}; choose an output path in a "
                         "writable directory")


def _make_parent(dest: Path) -> None:
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in dest.parents if p.exists() and not p.is_dir()), dest.parent)
        raise _cannot_write(dest, f"{blocker} is not a directory") from None
    except OSError as exc:
        raise _cannot_write(dest, f"cannot create {dest.parent} ({exc.strerror})") from None


def check_output_tree(folder: PathLike, files: Iterable[str] = ()) -> None:
    """Fail before any work if ``folder``, or any of ``files`` (paths relative to it),
    cannot be written: a file where a folder must be, a FIFO or device where a file must
    be, or a folder without write permission."""
    out = Path(folder)
    existing = out
    while not os.path.lexists(existing) and existing != existing.parent:
        existing = existing.parent
    if not _can_create_in(existing):
        raise PhongkitError(f"cannot write into {out}: {existing} is not a writable folder; "
                            "choose another output folder with -o")
    for relative in files:
        target = out / relative
        for parent in reversed(target.relative_to(out).parents[:-1]):
            inside = out / parent
            if os.path.lexists(inside) and not inside.is_dir():
                raise PhongkitError(f"cannot write {target}: {inside} is a file where phongkit "
                                    "writes a folder; move it away or choose another output "
                                    "folder with -o")
        check_file_target(target)


def _can_create_in(folder: Path) -> bool:
    """Whether a folder can be made inside ``folder``: tried (and removed), since the mode
    bits do not tell: root passes ``os.access`` on /proc, where nothing can be made."""
    if not folder.is_dir():
        return False
    probe = folder / f".phongkit-probe-{os.getpid()}-{uuid.uuid4().hex[:12]}"
    with interrupts.deferred():  # a Ctrl-C between the two would leave the probe behind
        try:
            probe.mkdir()
        except OSError:
            return False
        probe.rmdir()
    return True


# --------------------------------------------------------------------------- writing


def atomic_write(path: PathLike, content: Content) -> Path:
    """Write ``content`` to ``path`` atomically (temporary file, fsync, rename).

    Parent folders are created. Raises :class:`PhongkitError` naming the path when the
    destination is not a regular file or cannot be written; nothing is left behind on any
    failure, ``KeyboardInterrupt`` included. Exceptions of a writer function other than
    ``OSError`` propagate unchanged (after the clean-up). Returns the path.
    """
    dest = Path(path)
    check_file_target(dest)
    _make_parent(dest)
    # Keep the suffix: writers that infer the format from the name see the right one.
    tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex[:12]}.tmp{dest.suffix}")
    try:
        # O_EXCL claims the name; the mode honours the umask like a normal file would.
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        if callable(content):
            os.close(fd)
            content(tmp)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        else:
            data = content.encode("utf-8") if isinstance(content, str) else bytes(content)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        check_file_target(dest)  # again: something may have appeared there meanwhile
        os.replace(tmp, dest)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise _cannot_write(dest, exc.strerror or str(exc)) from None
        raise
    return dest


# -------------------------------------------------------------------------- checksums


def file_sha256(path: PathLike) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB chunks); PhongkitError if unreadable."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                digest.update(chunk)
    except OSError as exc:
        raise PhongkitError(f"cannot read {path} to checksum it: {exc.strerror}") from None
    return digest.hexdigest()


def checksum_path(path: PathLike) -> Path:
    """``NAME.sha256`` beside ``NAME.exr``."""
    return Path(path).with_suffix(CHECKSUM_SUFFIX)


def write_checksum(path: PathLike) -> Path:
    """Write ``path``'s checksum file (``sha256sum -c`` format) atomically; returns it."""
    target = Path(path)
    return atomic_write(checksum_path(target), f"{file_sha256(target)}  {target.name}\n")


def read_checksum(path: PathLike) -> str | None:
    """The SHA-256 that ``path``'s checksum file records for it, or None when the file is
    missing, unreadable, not in ``sha256sum`` format or about another file."""
    target = Path(path)
    try:
        line = checksum_path(target).read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError):
        return None
    match = _CHECKSUM_LINE.match(line)
    if not match or match.group(2) != target.name:
        return None
    return match.group(1).lower()


# ------------------------------------------------------------------ staged folders


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def clear_stale_staging(folder: PathLike) -> list[Path]:
    """Remove the staging folders in ``folder`` whose run is gone; returns them."""
    out = Path(folder)
    removed = []
    try:
        entries = list(out.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(STAGING_PREFIX) or not entry.is_dir() or entry.is_symlink():
            continue
        match = _STAGING_NAME.match(entry.name)
        if match and _pid_alive(int(match.group(1))):
            continue  # a run that is still writing (this one included)
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry)
    return removed


@contextlib.contextmanager
def staged_folder(folder: PathLike, *, label: str = "",
                  last: tuple[str, ...] = ("index.html", "metrics.json")) -> Iterator[Path]:
    """Yield a hidden staging folder inside ``folder``; write the tree into it.

    On success every file is moved to the same relative path under ``folder`` (files
    named in ``last`` after the others, so that a page or metrics.json never points at a
    file that is not there yet); all destinations are checked before the first move. On
    failure or interruption the staging folder is removed and ``folder`` keeps what it
    had. Staging folders of runs that are gone are removed first.
    """
    out = Path(folder)
    check_output_tree(out)
    out.mkdir(parents=True, exist_ok=True)
    clear_stale_staging(out)
    name = f"{STAGING_PREFIX}{label + '-' if label else ''}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    staging = out / name
    staging.mkdir()
    try:
        yield staging
        files = sorted((p for p in staging.rglob("*") if p.is_file()),
                       key=lambda p: (p.name in last, str(p)))
        relative = [p.relative_to(staging) for p in files]
        check_output_tree(out, [r.as_posix() for r in relative])
        for source, rel in zip(files, relative):
            target = out / rel
            _make_parent(target)
            os.replace(source, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
