"""The old path of :mod:`sb3_vgcrl.posterior` (q's module before its rename on 2026-12-22).

Zips saved before then pickle q's config as ``sb3_vgcrl.discriminator.PosteriorConfig``, so that name stays
importable here without a warning; any other name warns and is taken from :mod:`sb3_vgcrl.posterior`.
"""

import warnings
from typing import Any

from sb3_vgcrl import posterior
from sb3_vgcrl.posterior import PosteriorConfig

__all__ = ["PosteriorConfig"]
_RENAMED = {"Discriminator": "FamilyPosterior"}


def __getattr__(name: str) -> Any:
    new = _RENAMED.get(name, name)
    if not hasattr(posterior, new):
        raise AttributeError(f"module 'sb3_vgcrl.discriminator' has no attribute {name!r}")
    warnings.warn(f"sb3_vgcrl.discriminator.{name} is now sb3_vgcrl.posterior.{new}", DeprecationWarning, stacklevel=2)
    return getattr(posterior, new)
