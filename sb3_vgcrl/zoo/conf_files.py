"""The hyperparameter files (rl-zoo's YAML of env id -> hyperparameters): the shipped ones (``vgcrl_sac.yml``, the
default, and ``metra.yml``, named by a bare name) or a user's, and an env's entry in one."""

import difflib
import importlib.resources
import pathlib
from typing import Any, Dict, Optional, Union

import yaml

from sb3_vgcrl.checks import UserError

#: the shipped file ``train`` reads without ``-conf``
DEFAULT_FILE = "vgcrl_sac.yml"


def read_file(path: Optional[Union[str, pathlib.Path]] = None) -> Dict[str, Dict[str, Any]]:
    """The hyperparameter file: ``path``, or one shipped in the package: ``vgcrl_sac.yml`` by default, or the one
    a bare name that is not a file here names (``metra``: METRA's presets, ``sb3_vgcrl/data/metra.yml``)."""
    shipped = DEFAULT_FILE if path is None else shipped_conf_name(path)
    try:
        if shipped is not None:
            text = importlib.resources.files("sb3_vgcrl.data").joinpath(shipped).read_text()
            name = f"sb3_vgcrl/data/{shipped}"
        else:
            assert path is not None
            text, name = pathlib.Path(path).read_text(), str(path)
        data = yaml.safe_load(text)
    except OSError as error:
        raise UserError(f"-conf: cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise UserError(f"-conf: {path} is not valid YAML: {error}") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise UserError(f"-conf: {name} must map env ids to mappings of hyperparameters")
    return data


def shipped_conf_name(path: Union[str, pathlib.Path]) -> Optional[str]:
    """The file name of the shipped hyperparameter file ``path`` names (``metra`` or ``metra.yml``, not a file
    here), else None."""
    given = pathlib.Path(path)
    if given.exists() or given.parent != pathlib.Path("."):
        return None
    name = given.name if given.suffix == ".yml" else f"{given.name}.yml"
    return name if importlib.resources.files("sb3_vgcrl.data").joinpath(name).is_file() else None


def close_matches(word: str, choices) -> str:
    matches = difflib.get_close_matches(word, list(choices), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(matches)}?)" if matches else ""


#: the entry for env ids the file has no entry of (rl-zoo's habit of a catch-all)
DEFAULT_ENTRY = "default"


def entry_for(env_id: str, data: Dict[str, Dict[str, Any]], source: str) -> Dict[str, Any]:
    """The env's entry, else the file's ``default`` entry (see :func:`uses_default_entry`)."""
    if env_id in data:
        return dict(data[env_id])
    if DEFAULT_ENTRY in data:
        return dict(data[DEFAULT_ENTRY])
    raise UserError(f"--env: no entry for {env_id!r} in {source}{close_matches(env_id, data)}")


def uses_default_entry(env_id: str, data: Dict[str, Dict[str, Any]]) -> bool:
    return env_id not in data and DEFAULT_ENTRY in data
