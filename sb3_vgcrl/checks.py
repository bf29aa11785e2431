"""Argument checks shared by every module: each error names the field, the value and what is allowed.

They raise :class:`ValueError` before anything long starts; the commands report a
``ValueError`` (:class:`UserError` is one) as one line with exit code 2
(:func:`sb3_vgcrl.zoo.cli.exit_on_user_error`).
"""

import importlib
import math
import os
import pathlib
from typing import Any, Dict, Iterable, Optional

import numpy as np
import torch as th


class UserError(ValueError):
    """Bad input (a flag, a file, a hyperparameter, a run that does not exist); its message is one line."""


#: the largest seed a run takes: numpy seeds below 2**32, and a run's envs and eval envs add small offsets to it
MAX_SEED = 2**31 - 1


def check_int(name: str, value: Any, minimum: Optional[int] = None, message: Optional[str] = None,
              maximum: Optional[int] = None) -> int:
    """An integer (not a bool) ``>= minimum`` and ``<= maximum``.

    :return: it as ``int``.

    :param message: what the error says instead of "must be an integer >= minimum".
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or (minimum is not None and value < minimum) \
            or (maximum is not None and value > maximum):
        if minimum is not None and maximum is not None:
            bound = f" in {minimum}..{maximum}"
        else:
            bound = f" >= {minimum}" if minimum is not None else f" <= {maximum}" if maximum is not None else ""
        raise ValueError(f"{name}: {message or 'must be an integer' + bound}, got {value!r}")
    return int(value)


def check_int_flags(args: Any, minimums: Dict[str, int], maximums: Optional[Dict[str, int]] = None) -> None:
    """Each integer flag given (not ``None``) is ``>= minimums[dest]`` (and ``<= maximums[dest]``), before any work.

    :param minimums: argparse dests (``n_targets`` is ``--n-targets``) and their least values.
    :raises ValueError: naming the flag, the value and what is allowed.
    """
    for dest, minimum in minimums.items():
        value = getattr(args, dest, None)
        if value is not None:
            check_int("--" + dest.replace("_", "-"), value, minimum=minimum, maximum=(maximums or {}).get(dest))


def check_number(name: str, value: Any, minimum: Optional[float] = None, maximum: Optional[float] = None,
                 strict_minimum: bool = False, strict_maximum: bool = False) -> float:
    """A finite real number (not a bool) within the bounds.

    :return: it as ``float``."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
    if ok and minimum is not None:
        ok = value > minimum if strict_minimum else value >= minimum
    if ok and maximum is not None:
        ok = value < maximum if strict_maximum else value <= maximum
    if not ok:
        bounds = []
        if minimum is not None:
            bounds.append(f"{'>' if strict_minimum else '>='} {minimum}")
        if maximum is not None:
            bounds.append(f"{'<' if strict_maximum else '<='} {maximum}")
        where = f" {' and '.join(bounds)}" if bounds else ""
        raise ValueError(f"{name}: must be a finite number{where}, got {value!r}")
    return float(value)


def check_choice(name: str, value: Any, allowed: Iterable[str]) -> str:
    """One of ``allowed``.

    :return: ``value``."""
    allowed = tuple(allowed)
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}: unknown value {value!r}; allowed: {', '.join(allowed)}")
    return value


def busy_machine_warning(threads: int, load: Optional[float] = None, cores: Optional[int] = None) -> Optional[str]:
    """A warning when the machine's cores are already busy (1-minute load average >= cores - 0.5), since
    torch threads that compete for cores slow every process on them (docs/install.md, Threads); else None."""
    cores = cores if cores is not None else (os.cpu_count() or 1)
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:  # no load average on this system
            return None
    if load < cores - 0.5:
        return None
    return (f"warning: the machine is already busy (load {load:.1f} on {cores} cores); this run's {threads} torch "
            f"thread{'s' if threads > 1 else ''} will compete for them and every process on them slows down "
            f"(docs/install.md, Threads: one thread per run, at most one run per core)")


def check_device(device: str) -> None:
    """A device string torch can parse (SB3 falls back to the CPU where CUDA is missing)."""
    if device == "auto":
        return
    try:
        th.device(device)
    except (RuntimeError, ValueError):
        raise UserError(f"--device: unknown device {device!r}; allowed: auto, cpu, cuda, cuda:<index>, mps") from None


def check_writable_folder(flag: str, folder: pathlib.Path) -> None:
    """``folder`` is (or can be made as) a folder this process can write in."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UserError(f"{flag}: {existing} is a file, not a folder (cannot make {folder})")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"{flag}: cannot write in {existing} (permission denied)")


def load_class(name: str, what: str) -> type:
    """``"package.module.Class"`` (or ``package.module:Class``) imported, as rl-zoo's ``get_class_by_name``.

    :raises UserError: a module or class that cannot be found, naming ``what``."""
    module_name, _, class_name = name.replace(":", ".").rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError) as error:
        raise UserError(f"{what}: cannot load {name!r}: {error}") from None
