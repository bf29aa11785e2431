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
def atomic_open(path: Union[str, pathlib.Path], mode: str = "wb") -> Iterator[IO]:
    """Write to a temporary file beside ``path`` and rename it over ``path`` on success."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, mode) as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
