"""Writing files so that a reader never sees a torn one, a failed write never replaces good data,
and a team can share them; and reading back what a write or a crash may have cut short.

Every writer of the project (clouds, depth images, specs, ``build.json``, reports and figures,
exports, label files) goes through `write_atomic` (bytes) or `write_with` (a library that writes
to a path: Open3D's PNG writer, matplotlib). Both write to ``.<name>.<pid>-<random>.tmp<suffix>``
in the target's folder, check the result (the byte count; for a PLY its header and vertex count
against the file size, for a PNG its signature and final IEND chunk), fsync, and only then
``os.replace`` it over the target. Any failure (ENOSPC, EFBIG, EIO, a check) removes the
temporary file, leaves the earlier file in place and raises `WriteError` (an `InputError`: the
CLI's one line, exit 2) naming the target and the OS error. Temporary files whose owning process
is gone (a kill -9) are removed by the next write of the same target (`remove_stale_temporaries`).

A file-size limit (``ulimit -f``, RLIMIT_FSIZE) sends SIGXFSZ, whose default action kills the
process without a word; `dnbv` ignores it (`ignore_file_size_signal`) so that such a write fails
with EFBIG and is reported like a full disk.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import signal
import time
from collections.abc import Callable
from pathlib import Path

from planner.base.errors import InputError


class WriteError(InputError):
    """A write that did not complete: the target keeps its earlier content."""


def umask() -> int:
    """The process's umask, read without changing it (os.umask sets it for every thread)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022


def ignore_file_size_signal() -> None:
    """Ignore SIGXFSZ, so exceeding RLIMIT_FSIZE makes write() fail with EFBIG (reported as a
    failed write) instead of killing the process."""
    if hasattr(signal, "SIGXFSZ"):
        with contextlib.suppress(ValueError, OSError):  # ValueError: not the main thread
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def os_reason(error: BaseException) -> str:
    """'[Errno 28] No space left on device' (no file name: the caller names the file)."""
    if isinstance(error, OSError) and error.errno is not None:
        return f"[Errno {error.errno}] {error.strerror or os.strerror(error.errno)}"
    return str(error) or type(error).__name__


def write_failed(path: Path | str, reason: BaseException | str) -> WriteError:
    text = reason if isinstance(reason, str) else os_reason(reason)
    return WriteError(f"{path}: write failed: {text}")


# ---------------------------------------------------------------- owners of temporary files


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (a killed process not yet reaped)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


_LEGACY_TEMPORARY = re.compile(r"\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.tmp")  # tempfile.mkstemp's: no owner
LEGACY_AGE = 3600.0  # s: an ownerless temporary file older than this is stale


def temporary_path(path: Path) -> Path:
    """``<folder>/.<name>.<pid>-<random>.tmp<suffix>`` (the suffix kept for libraries that choose
    the format by it)."""
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")


def remove_stale(folder: Path, pattern: re.Pattern) -> list[Path]:
    """Remove the entries of ``folder`` (files or folders) whose whole name matches ``pattern``
    and whose group ``pid`` names a process that is gone; returns them."""
    import shutil

    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None or pid_alive(int(match["pid"])):
            continue
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
    return removed


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Remove the temporary files of target ``path`` left by processes that are gone (and, from
    before they were named by their owner, those older than an hour); returns them."""
    name = re.escape(path.name)
    removed = remove_stale(path.parent, re.compile(rf"\.{name}\.(?P<pid>\d+)-[0-9a-f]+\.tmp(?:\.[^.]*)?"))
    for candidate in path.parent.glob(f".{glob_escape(path.name)}.*.tmp"):
        legacy = _LEGACY_TEMPORARY.fullmatch(candidate.name)
        with contextlib.suppress(OSError):
            if legacy and legacy["name"] == path.name and time.time() - candidate.stat().st_mtime > LEGACY_AGE:
                candidate.unlink()
                removed.append(candidate)
    return removed


def glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


# ---------------------------------------------------------------- checks of written (or read) files


def check_written(path: Path, shown: Path | str | None = None) -> None:
    """Verify a file that was just written by its format: PLY (header and vertex count against
    the size), PNG (signature and IEND). InputError naming ``shown`` (default ``path``)."""
    suffix = path.suffix.lower()
    if suffix == ".ply":
        check_ply(path, shown)
    elif suffix == ".png":
        check_png(path, shown)


def check_png(path: Path, shown: Path | str | None = None) -> None:
    """A PNG must start with its signature and end with the IEND chunk (else it was cut off)."""
    shown = path if shown is None else shown
    with open(path, "rb") as handle:
        head = handle.read(8)
        handle.seek(0, os.SEEK_END)
        size = handle.tell()
        handle.seek(max(size - 12, 0))
        tail = handle.read(12)
    if head != b"\x89PNG\r\n\x1a\n":
        raise InputError(f"{shown}: not a PNG file")
    if size < 8 + 12 or tail[4:8] != b"IEND":
        raise InputError(f"{shown}: truncated: the PNG has no end chunk ({size} bytes)")


PLY_TYPES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1,
    "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip
PLY_HEADER_LIMIT = 1 << 16


def check_ply(path: Path, shown: Path | str | None = None) -> int:
    """Check a PLY's header against the file's size before anything reads (or allocates) the
    vertices: a file holding fewer vertices than its header says is "truncated: header says N
    vertices, file holds M". Returns N. Reads at most the header and, for ASCII, counts lines."""
    shown = path if shown is None else shown
    with open(path, "rb") as handle:
        head = handle.read(PLY_HEADER_LIMIT)
        size = os.fstat(handle.fileno()).st_size
        end = head.find(b"end_header")
        if not head.startswith(b"ply") or end < 0:
            what = "no 'end_header' in its first 64 KiB" if head.startswith(b"ply") else "does not start with 'ply'"
            raise InputError(f"{shown}: not a PLY file ({what})")
        body = head.index(b"\n", end) + 1 if b"\n" in head[end:] else len(head)
        try:
            lines = head[:end].decode("ascii").splitlines()
        except UnicodeDecodeError:
            raise InputError(f"{shown}: not a PLY file (its header is not ASCII)") from None
        fmt, elements = None, []  # [name, count, row bytes or None (list property)]
        for line in lines[1:]:
            words = line.split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            try:
                if words[0] == "format":
                    fmt = words[1]
                elif words[0] == "element":
                    elements.append([words[1], int(words[2]), 0])
                elif words[0] == "property" and elements:
                    if words[1] == "list":
                        elements[-1][2] = None
                    elif elements[-1][2] is not None:
                        elements[-1][2] += PLY_TYPES[words[1]]
            except (IndexError, KeyError, ValueError):
                raise InputError(f"{shown}: not a PLY file (bad header line {line!r})") from None
        if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
            raise InputError(f"{shown}: not a PLY file (format {fmt!r})")
        vertex = next((e for e in elements if e[0] == "vertex"), None)
        if vertex is None or vertex[1] < 0:
            raise InputError(f"{shown}: not a PLY file (no vertex element)")
        claimed = vertex[1]
        if fmt == "ascii":
            handle.seek(body)
            held = 0
            for line in handle:  # cheap next to parsing; stops being counted once enough are seen
                if line.strip():
                    held += 1
                    if held >= claimed and claimed > 0:
                        break
            if held < claimed:
                raise InputError(f"{shown}: truncated: header says {claimed} vertices, file holds {held}")
            return claimed
        before = 0  # bytes of the elements stored before the vertices
        for name, count, row in elements:
            if name == "vertex":
                break
            if row is None:
                return claimed  # a list element first: the vertices' offset is unknown without parsing
            before += count * row
        row = vertex[2]
        if not row:
            return claimed  # list properties in the vertex: not checked here, the reader checks
        held = max(size - body - before, 0) // row
        if held < claimed:
            raise InputError(f"{shown}: truncated: header says {claimed} vertices, file holds {held}")
        return claimed


def ply_bytes(points, dtype: str = "<f4") -> bytes:
    """A binary little-endian PLY of (N, 3) points (float32 ``<f4`` or float64 ``<f8``)."""
    import numpy as np

    array = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3), dtype=dtype)
    kind = {"<f4": "float", "<f8": "double"}[dtype]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment dnbv\n"
        f"element vertex {len(array)}\n" + "".join(f"property {kind} {axis}\n" for axis in "xyz") + "end_header\n"
    )
    return header.encode("ascii") + array.tobytes()


# ---------------------------------------------------------------- the writes


def check_output_place(path: Path | str, what: str = "") -> Path:
    """A file will be written at ``path``: InputError (one line) unless it is a file or nothing
    and its folder is a folder (or can be made). Call before any work or any other write."""
    path = Path(path)
    label = f"{what} {path}" if what else str(path)
    if path.is_dir():
        raise InputError(f"{label}: is a folder; expected a file path")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{label}: {parent} is not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(f"{label}: folder {parent} is not writable")
            break
    return path


def check_output_folder(folder: Path | str, what: str = "") -> Path:
    """A folder will be written (made if missing): InputError unless it is a folder or nothing."""
    folder = Path(folder)
    label = f"{what} {folder}" if what else str(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{label}: exists and is not a folder")
    for parent in folder.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{label}: {parent} is not a folder")
            break
    return folder


def _make_folder(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise InputError(f"{path}: write failed: {path.parent} is not a folder") from None
    except OSError as error:
        raise write_failed(path, error) from None


def _finish(tmp: Path, path: Path) -> None:
    """Check, publish permissions, fsync, rename over ``path``, fsync the folder."""
    try:
        check_written(tmp, f"{path}: write failed: read back")
    except InputError as error:
        raise WriteError(str(error)) from None
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fchmod(fd, 0o666 & ~umask())
        os.fsync(fd)
    finally:
        os.close(fd)
    if path.is_dir():
        raise WriteError(f"{path}: write failed: it is a folder")
    os.replace(tmp, path)
    fsync_folder(path.parent)


def fsync_folder(folder: Path) -> None:
    """fsync a folder (its new entries survive a crash); best effort."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_atomic(path: Path | str, data: bytes) -> None:
    """Write ``data`` to ``path`` through a checked temporary file (module docstring): readers see
    the old file or the new one, never a torn one, and a failed write keeps the old one and raises
    `WriteError`. The file gets the usual permissions (0666 less the umask), not the 0600 of a
    temporary file: label files and exports are shared by a team."""
    _publish(Path(path), lambda tmp: _write_bytes(tmp, data), allow_empty=True)


def write_with(path: Path | str, write: Callable[[Path], object]) -> None:
    """Like `write_atomic` for a library that writes to a path: ``write(tmp)`` writes the file
    (a result of False counts as a failure: Open3D's writers), which is then checked as the
    format allows (PLY, PNG; never empty), fsynced and renamed over ``path``."""
    _publish(Path(path), write, allow_empty=False)


def _write_bytes(tmp: Path, data: bytes) -> None:
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        view, written = memoryview(data), 0
        while written < len(view):
            count = os.write(fd, view[written:])
            if count <= 0:
                raise OSError(f"wrote {written} of {len(view)} bytes")
            written += count
    finally:
        os.close(fd)
    if os.stat(tmp).st_size != len(data):
        raise OSError(f"wrote {len(data)} bytes, the file holds {os.stat(tmp).st_size}")


def _publish(path: Path, write: Callable[[Path], object], allow_empty: bool) -> None:
    """``write(tmp)``, check, fsync, rename over ``path``; on any failure remove tmp, keep path."""
    _make_folder(path)
    remove_stale_temporaries(path)
    tmp = temporary_path(path)
    try:
        if write(tmp) is False or not tmp.is_file():
            raise WriteError(f"{path}: write failed: {_likely_reason(tmp)}")
        if not allow_empty and tmp.stat().st_size == 0:
            raise WriteError(f"{path}: write failed: nothing was written")
        _finish(tmp, path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        raise write_failed(path, error) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _likely_reason(tmp: Path) -> str:
    """Why a library's write (which gives no errno) failed: the file-size limit or a full disk,
    when either is plainly the case."""
    import resource

    try:
        size = tmp.stat().st_size if tmp.exists() else 0
        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if limit != resource.RLIM_INFINITY and size + (1 << 16) >= limit:  # a buffered write went past it
            return os_reason(OSError(27, os.strerror(27)))
        fs = os.statvfs(tmp.parent)
        if fs.f_bavail * fs.f_frsize < 1 << 20:
            return os_reason(OSError(28, os.strerror(28)))
    except OSError:
        pass
    return "the writer reported an error"


def write_json(path: Path | str, data, indent: int | None = 1) -> None:
    """``json.dumps(data, indent=indent)`` through `write_atomic`."""
    import json

    write_atomic(path, json.dumps(data, indent=indent).encode("utf-8"))


@contextlib.contextmanager
def quiet_open3d():
    """Open3D's own warnings off for the block (a failed write is reported as a `WriteError`)."""
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        yield
