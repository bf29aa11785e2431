"""Atomic writes: a file is either the old one or the complete new one, never half-written."""

import contextlib
import os
import pathlib
from typing import IO, Iterator, Union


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
