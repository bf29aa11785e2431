"""Argument checks shared by every module: each error names the field, the value and what is allowed.

They raise :class:`ValueError` before anything long starts; the commands report a
``ValueError`` (:class:`UserError` is one) as one line with exit code 2
(:func:`sb3_vgcrl.cli.exit_on_user_error`).
"""

import math
from typing import Any, Iterable, Optional

import numpy as np


class UserError(ValueError):
    """Bad input (a flag, a file, a hyperparameter, a run that does not exist); its message is one line."""


def check_int(name: str, value: Any, minimum: Optional[int] = None, message: Optional[str] = None) -> int:
    """An integer (not a bool) ``>= minimum``. :return: it as ``int``.

    :param message: what the error says instead of "must be an integer >= minimum".
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or (minimum is not None and value < minimum):
        bound = f" >= {minimum}" if minimum is not None else ""
        raise ValueError(f"{name}: {message or 'must be an integer' + bound}, got {value!r}")
    return int(value)


def check_number(name: str, value: Any, minimum: Optional[float] = None, maximum: Optional[float] = None,
                 strict_minimum: bool = False, strict_maximum: bool = False) -> float:
    """A finite real number (not a bool) within the bounds. :return: it as ``float``."""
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
    """One of ``allowed``. :return: ``value``."""
    allowed = tuple(allowed)
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}: unknown value {value!r}; allowed: {', '.join(allowed)}")
    return value
