"""Atomic writes: a file is either the old one or the complete new one, never half-written."""

import contextlib
import os
import pathlib
import re
import shutil
from typing import IO, Iterator, List, Optional, Union


def with_suffix(path: Union[str, pathlib.Path], suffix: str) -> pathlib.Path:
    """SB3's naming rule: add ``.suffix`` when the path has none."""
    path = pathlib.Path(path)
    return path if path.suffix else path.with_name(f"{path.name}.{suffix}")


@contextlib.contextmanager
def atomic_path(path: Union[str, pathlib.Path]) -> Iterator[pathlib.Path]:
    """A temporary path beside ``path`` (same suffix, for writers that go by it), renamed over
    ``path`` when the block succeeds and removed when it fails."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_open(path: Union[str, pathlib.Path], mode: str = "wb") -> Iterator[IO]:
    """Open a file for writing that appears at ``path`` only once complete."""
    with atomic_path(path) as tmp, open(tmp, mode) as file:
        yield file
        file.flush()
        os.fsync(file.fileno())


def _temp_owner(path: pathlib.Path) -> Optional[int]:
    """The process id in an :func:`atomic_path` temporary name ``.<stem>.tmp-<pid><suffix>``, else None."""
    match = re.fullmatch(r"\..+\.tmp-(\d+)(\.[^.]*)?", path.name)
    return int(match.group(1)) if match else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_temp_files(folder: Union[str, pathlib.Path]) -> List[pathlib.Path]:
    """Remove the temporary files (and staging folders) that a killed process (SIGKILL, power loss)
    left in ``folder``; those of live processes stay.

    :return: the removed paths."""
    removed = []
    for path in pathlib.Path(folder).glob(".*.tmp-*"):
        pid = _temp_owner(path)
        if pid is None or pid == os.getpid() or _alive(pid):
            continue
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed
