"""Output folders of the command line: checked before any work, locked while a run writes, and an old
run moved aside (not deleted) by ``--overwrite``.

Why up front: a read-only or full ``--out`` used to be found at the first write, after the specimen build
and the whole run. :func:`check_writable` writes and removes a probe file and compares the free space
with an estimate of what the run will write, so the user learns it in the first second.

Why a lock: two runs started on one folder overwrote each other's ``results.h5`` (one crashed in its
report, and a tension summary sat beside a compression results.h5). :class:`OutputLock` holds an
``fcntl.flock`` on ``DIR/.warpdem.lock`` for the life of the process; the kernel drops it when the process
ends in any way (``kill -9`` included), so a lock is never stale.
"""

from __future__ import annotations

import datetime
import errno
import os
import shutil
from pathlib import Path

from ..record import OutputError

#: Bytes of results.h5 per particle, with room for the ``.tmp`` beside the previous file at a rewrite:
#: 2 x (870 B per particle of a specimen checkpoint + about 300 B of displacement frames), measured on the
#: 2,158-particle test specimen (1.88 MB specimen file, 2.49 MB results.h5 with 40 frames), rounded up.
BYTES_PER_PARTICLE = 3000
#: Never ask for less free space than this [bytes] (figures, summary, USD stage of a small run).
MIN_FREE_BYTES = 16 * 2**20
LOCK_NAME = ".warpdem.lock"
#: The files of a loading run (what ``--overwrite`` moves aside).
RUN_FILES = (
    "results.h5", "results.h5.tmp", "summary.json", "stress_strain.png", "cracks_vs_strain.png",
    "crack_maps.png", "displacement_slices.png", "loading.usdc",
)  # fmt: skip


def required_bytes(particles: int) -> int:
    """Free space [bytes] a run of ``particles`` particles needs in its output folder (BYTES_PER_PARTICLE)."""
    return max(MIN_FREE_BYTES, BYTES_PER_PARTICLE * int(particles))


def _describe(exc: OSError) -> str:
    name = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    return f"{exc.strerror or exc}{f' ({name})' if name else ''}"


def check_writable(folder, need_bytes: int = 0, what: str = "--out") -> Path:
    """Create ``folder`` (and parents) if needed and prove it writable: a probe file is written, flushed
    and removed. Then require ``need_bytes`` of free space there.

    Raises:
        OutputError: one line naming ``what``, the folder and the cause (read-only file system, no
            permission, not a folder, too little space: needed and free in MB).
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(exc.errno, f"{what} {str(folder)!r} cannot be created: {_describe(exc)}") from None
    probe = folder / f".warpdem-write-test-{os.getpid()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.write(fd, b"warpdem")
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise OutputError(exc.errno, f"{what} {str(folder)!r} is not writable: {_describe(exc)}") from None
    finally:
        try:
            probe.unlink()
        except OSError:
            pass
    free = shutil.disk_usage(folder).free
    if free < need_bytes:
        raise OutputError(
            errno.ENOSPC,
            f"{what} {str(folder)!r} has {free / 1e6:.1f} MB free; this run needs about "
            f"{need_bytes / 1e6:.1f} MB (free some space or choose another folder)",
        )
    return folder


class OutputBusy(OutputError):
    """Another process holds the lock of the output folder."""


class OutputLock:
    """An exclusive lock on an output folder for as long as this object is held (module docstring).

    ``with OutputLock(dir):`` or ``lock = OutputLock(dir).acquire()`` ... ``lock.release()``. ``name``:
    the lock file in ``folder`` (``warpdem specimen`` locks one file's name, so that two specimens can be
    built side by side in one folder); ``target``: what a refusal names (default: the folder).
    """

    def __init__(self, folder, what: str = "--out", name: str = LOCK_NAME, target=None):
        self.folder = Path(folder)
        self.path = self.folder / name
        self.what = what
        self.target = Path(target) if target is not None else self.folder
        self._fd = None

    def acquire(self) -> OutputLock:
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.read(fd, 200).decode("utf-8", "replace").strip() or "unknown process"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise OutputBusy(
                    errno.EBUSY,
                    f"{self.what} {str(self.target)!r} is in use by another warpdem run ({holder}); wait "
                    f"for it to end or choose another {'folder' if self.target == self.folder else 'file'}",
                ) from None
            raise
        started = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}, started {started}".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def move_aside(folder, names=RUN_FILES) -> Path | None:
    """Move the files ``names`` of ``folder`` that exist into ``folder/replaced-<UTC time>/`` at once
    (``--overwrite``): a kill before the new run's first write then leaves no old results.h5 that a
    ``--resume`` would continue. Returns the new subfolder, or ``None`` when there was nothing to move."""
    folder = Path(folder)
    present = [name for name in names if (folder / name).exists()]
    if not present:
        return None
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    aside = folder / f"replaced-{stamp}"
    aside.mkdir()
    for name in present:
        os.replace(folder / name, aside / name)
    return aside


__all__ = [
    "BYTES_PER_PARTICLE", "LOCK_NAME", "MIN_FREE_BYTES", "OutputBusy", "OutputLock", "RUN_FILES",
    "check_writable", "move_aside", "required_bytes",
]  # fmt: skip
