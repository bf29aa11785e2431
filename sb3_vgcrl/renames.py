"""The names before q's rename of 2026-12-22 (``disc_*``, ``discriminator``), mapped to today's: hyperparameters
(keys of YAML entries, ``-params`` and keyword arguments), attributes and zip entries still load under them,
with a warning that names the new one."""

import warnings
from typing import Any, Dict

#: names before q's rename of 2026-12-22 (hyperparameters, attributes, zip entries) -> today's: q is "posterior" everywhere
RENAMED = {
    "disc_learning_rate": "posterior_learning_rate",
    "disc_batch_size": "posterior_batch_size",
    "disc_gradient_steps": "posterior_gradient_steps",
    "disc_n_updates": "posterior_n_updates",
    "discriminator": "posterior",
    "disc_optimizer": "posterior_optimizer",
    "disc_trainer": "posterior_trainer",
}
#: the hyperparameters among them (keys of YAML entries, ``-params`` and keyword arguments)
RENAMED_HYPERPARAMETERS = {old: new for old, new in RENAMED.items() if old.endswith(("_rate", "_size", "_steps"))}


def renamed_hyperparameters(hyperparams: Dict[str, Any], where: str) -> Dict[str, Any]:
    """``hyperparams`` with each old key (:data:`RENAMED_HYPERPARAMETERS`) renamed, one warning per old key.

    :raises ValueError: an old key and its new name both given.
    """
    renamed = dict(hyperparams)
    for old, new in RENAMED_HYPERPARAMETERS.items():
        if old in renamed:
            if new in renamed:
                raise ValueError(f"{where}: {old!r} is the old name of {new!r}; give {new!r} only")
            warnings.warn(f"{where}: {old!r} is renamed {new!r}; write {new!r}", FutureWarning, stacklevel=3)
            renamed[new] = renamed.pop(old)
    return renamed
