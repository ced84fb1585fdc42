"""Small file helpers shared by every stage: atomic writes and content hashes."""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import re
import signal
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from cdprl.errors import CdprlError

# errno values of a full device or an exhausted quota, and their texts (h5py and safetensors report the
# failed write in a message whose errno attribute may be unset)
_NO_SPACE = {errno.ENOSPC: "No space left on device", errno.EDQUOT: "Disk quota exceeded"}
# the part of a temporary file's name after ".NAME.": "PID.RANDOM" (mkstemp's RANDOM has no dot) or, from
# before the PID was recorded, RANDOM alone; then ".tmp" and the suffix a writer may insist on (".tmp.c3d")
_TMP_TAIL = re.compile(r"(?:(\d+)\.)?[A-Za-z0-9_]+\.tmp(?:\.[A-Za-z0-9]+)?")


class Terminated(SystemExit):
    """SIGTERM (what Snakemake, SLURM and ``kill`` send) inside :func:`sigterm_raises`: raised in the main
    thread so that ``finally`` blocks run and :func:`atomic_path` removes its temporary file; exit status
    128 + 15, as the default action's."""


_terminated: list[Terminated] = []  # the SIGTERM received, if any (see atomic_path)


def _on_sigterm(signum: int, frame: object) -> None:
    exc = Terminated(128 + signum)
    _terminated.append(exc)
    raise exc


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block SIGTERM raises :class:`Terminated` (the CLI runs every command so); the previous
    handler is restored after it. A handler's exception is lost when it fires inside a weakref callback or
    ``__del__`` (Python ignores those), so :func:`atomic_path` also refuses to commit once one was received.
    Only the main thread can handle signals: elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hook = sys.unraisablehook

    def quiet(unraisable: Any) -> None:  # the lost exception is kept in _terminated: no traceback
        if not isinstance(unraisable.exc_value, Terminated):
            hook(unraisable)

    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    sys.unraisablehook = quiet
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        sys.unraisablehook = hook
        _terminated.clear()


def terminated() -> Terminated | None:
    """The :class:`Terminated` of a SIGTERM received inside :func:`sigterm_raises`, if any."""
    return _terminated[0] if _terminated else None


def _umask() -> int:
    """The process umask (read from /proc where it can be: ``os.umask`` can only be read by setting it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def no_space(exc: BaseException) -> str | None:
    """ "no space left on device" or "disk quota exceeded" if ``exc``, or an exception it was raised while
    handling (a writer's cleanup can fail in turn: matplotlib's PDF stream gives a zlib.error), reports
    that (ENOSPC, EDQUOT), else None."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in _NO_SPACE:
            return _NO_SPACE[e.errno].lower()
        text = next((t.lower() for t in _NO_SPACE.values() if t in str(e)), None)
        if text:
            return text
        e = e.__cause__ or e.__context__
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary files :func:`atomic_path` left beside ``path`` (a process killed mid-write):
    those of a process no longer running, and unnamed ones from before the writer's PID was recorded.
    A live writer's file stays. Returns the removed files."""
    path = Path(path)
    prefix = f".{path.name}."
    removed = []
    for name in glob.glob(glob.escape(str(path.parent / prefix)) + "*.tmp*"):
        tmp = Path(name)
        m = _TMP_TAIL.fullmatch(tmp.name[len(prefix) :])
        if m is None or (m.group(1) is not None and _alive(int(m.group(1)))):
            continue
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
            removed.append(tmp)
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    Nothing half-written is ever left under the final name, and the temporary file is removed on any
    failure (the CLI turns SIGTERM into an exception so this runs, :func:`sigterm_raises`; a SIGKILLed
    writer's file is removed by the next write of ``path``, :func:`remove_stale_temporaries`). A full
    device or quota is a one-line CdprlError naming ``path``. The file gets the mode a plain ``open``
    would give it (0666 minus the umask), not the private 0600 of mkstemp or of a writer that renames its
    own temporary file onto the path it is given (safetensors). ``suffix`` (e.g. ".c3d") ends the
    temporary name, for a writer that insists on an extension.
    """
    if suffix and not re.fullmatch(r"\.[A-Za-z0-9]+", suffix):
        raise ValueError(f"atomic_path suffix {suffix!r}: expected a dot and letters or digits")
    path = Path(path)
    tmp_path = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp" + suffix, dir=path.parent
        )
        tmp_path = Path(tmp)
        mode = 0o666 & ~_umask()
        os.fchmod(fd, mode)
        os.close(fd)
        yield tmp_path
        if _terminated:  # a SIGTERM whose exception Python dropped: never commit after it
            raise _terminated[0]
        os.chmod(tmp_path, mode)  # again: a writer may have put its own file there (safetensors: 0600)
        os.replace(tmp_path, path)
    except Exception as exc:
        full = no_space(exc)
        if full:
            raise CdprlError(f"{path}: {full} (nothing written under this name)") from None
        raise
    finally:
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
