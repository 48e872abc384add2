"""Writing results: JSON conversion, atomic files and whole output sets.

Every file is written under a temporary name beside its target and renamed into place
(:func:`write_atomic`), so no reader ever sees half a file. A command that writes a folder
of files (``simulate --out DIR``, ``crosscheck --out DIR``) writes them all into a temporary
sibling folder and renames that into place (:class:`OutputSet`): the set is replaced
whole, never mixed with a previous run's files, and a second run into the same folder at
the same time is refused. The output location is checked before anything is computed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from native_model import interrupt
from native_model.errors import InputError

#: File in every output folder flexlink wrote; a non-empty folder without it is not replaced.
MARKER = ".flexlink-output"


def to_jsonable(obj):
    """Convert numpy arrays and scalars (recursively) to plain JSON types.

    Non-finite floats become ``None`` (JSON has no NaN or infinity).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return to_jsonable(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def json_text(obj) -> str:
    """`obj` as indented JSON text with a final newline (see :func:`to_jsonable`)."""
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False) + "\n"


def print_json(obj) -> None:
    """Print `obj` as indented JSON on stdout."""
    sys.stdout.write(json_text(obj))
    sys.stdout.flush()


def _os_reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def write_atomic(path, data: bytes | str) -> Path:
    """Write a file under a temporary name in the same folder, then rename it into place.

    Parameters
    ----------
    path : path-like
        The target file; its folder is created if absent.
    data : bytes or str
        The content (str is written as UTF-8).

    Returns
    -------
    pathlib.Path
        The target.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o644)
        interrupt.check()  # an interrupted run renames nothing into place
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def check_output_file(path, suffix: str | None = None, parameter: str = "out") -> Path:
    """Check that `path` can be written as a file before anything is computed.

    Raises
    ------
    InputError
        (``parameter``) If `path` is an existing folder, lacks `suffix`, or its folder
        cannot be created or written.
    """
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        raise InputError(f"expected a {suffix} file name, got {str(path)!r}", parameter)
    if path.is_dir():
        raise InputError(f"{path} is a folder; give a file name", parameter)
    probe_folder(path.parent, parameter)
    return path


def probe_folder(folder: Path, parameter: str) -> None:
    """Create `folder` if needed and prove it writable by creating a file in it."""
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder} exists and is not a folder", parameter)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise InputError(f"cannot write in {folder}: {_os_reason(exc)}", parameter) from None


def take_lock(target: Path, parameter: str = "out"):
    """Lock the output `target` against a concurrent writer; return the open lock file
    (closing it releases the lock, as does the end of the process).

    The lock is an exclusive ``flock`` on the sibling file ``.<name>.lock`` (it stays).

    Raises
    ------
    InputError
        (``parameter``) If another run holds the lock.
    """
    target = Path(target).absolute()
    lock = open(target.parent / f".{target.name}.lock", "a")  # noqa: SIM115
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        lock.close()
        if exc.errno in (errno.EAGAIN, errno.EACCES):
            raise InputError(f"{target} is being written by another run", parameter) from None
        raise
    return lock


class OutputSet:
    """A folder of output files, written whole or not at all.

    Creating it checks the target (before the caller computes anything), takes a lock
    against a concurrent writer of the same target and makes a temporary sibling folder;
    :meth:`commit` renames that folder into place, replacing a previous output folder
    whole. :meth:`discard` (or leaving a ``with`` block by an exception) removes it.

    Parameters
    ----------
    target : path-like
        The output folder. If it exists it must be empty or an output folder flexlink
        wrote (it holds :data:`MARKER`).
    parameter : str, optional
        Name of the argument that gave `target`, for the errors (default ``"out"``).

    Raises
    ------
    InputError
        If the target is a file, a folder of other files, not writable, or being written
        by another run.
    """

    def __init__(self, target, parameter: str = "out"):
        self.target = Path(target).absolute()
        self.parameter = parameter
        t = self.target
        if t.exists() and not t.is_dir():
            raise InputError(f"{target} exists and is not a folder", parameter)
        if t.is_dir() and any(t.iterdir()) and not (t / MARKER).is_file():
            raise InputError(f"{target} holds files flexlink did not write; choose an empty or "
                             f"new folder", parameter)
        probe_folder(t.parent, parameter)
        self._lock = take_lock(self.target, parameter)
        try:
            self.path = Path(tempfile.mkdtemp(prefix=f".{t.name}.new-", dir=t.parent))
        except OSError as exc:
            self._release()
            raise InputError(f"cannot write in {t.parent}: {_os_reason(exc)}", parameter) from None
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self.path, 0o777 & ~umask)  # as a plain mkdir would (mkdtemp makes it private)
        (self.path / MARKER).write_text("written by flexlink; replaced whole by the next run\n")

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.close()  # closing drops the lock; the empty lock file stays (no race)
            self._lock = None

    def commit(self) -> Path:
        """Rename the finished set into place (replacing the previous one); return the target."""
        try:
            interrupt.check()
            old = None
            if self.target.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.old-", dir=self.target.parent))
                os.rename(self.target, old / "set")
            os.rename(self.path, self.target)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            self.discard()
            raise
        self._release()
        return self.target

    def discard(self) -> None:
        """Remove the unfinished set and release the lock."""
        shutil.rmtree(self.path, ignore_errors=True)
        self._release()

    def __enter__(self) -> OutputSet:
        """The set itself; its files go under :attr:`path`."""
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """Commit on success, discard on an exception."""
        if exc_type is None:
            self.commit()
        else:
            self.discard()


@contextlib.contextmanager
def file_pair(first, second):
    """Write two files that belong together (an archive and the document that names it).

    Yields a function ``write(path, data)`` that writes each file under a temporary name.
    Only when the block has ended without an error are both renamed into place, `first`
    then `second`; otherwise neither target is touched and the temporary files are removed.
    """
    staged = {}

    def write(path, data):
        path = Path(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        staged[path] = tmp
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o644)

    try:
        yield write
        interrupt.check()
        for target in (Path(first), Path(second)):
            os.replace(staged.pop(target), target)
    finally:
        for tmp in staged.values():
            Path(tmp).unlink(missing_ok=True)
