"""rl-zoo-style hyperparameter files: loading, ``-params`` overrides, key and type checks.

Each entry maps a key to a value; :data:`KEYS` lists every key with its allowed types, and
:func:`split_hyperparams` sends each to its consumer (the wrapper, the model, the run).
Values given as rl-zoo's ``"dict(a=1, b='x')"`` strings are parsed as Python literals.
"""

import ast
import difflib
import importlib.resources
import pathlib
from typing import Any, Dict, Optional, Tuple, Union

import yaml
from stable_baselines3.common.utils import LinearSchedule

from sb3_vgcrl.checks import UserError, check_int, check_number

DEFAULT_FILE = "vgcrl_sac.yml"

_number = (int, float)
_none = type(None)
# key -> (allowed types, consumer). Consumers: "model" (VGCRLSAC/SAC argument), "buffer"
# (replay_buffer_kwargs), "wrapper" (LatentGoalWrapper argument), "run" (the train command).
KEYS: Dict[str, Tuple[Tuple[type, ...], str]] = {
    # SAC
    "policy": ((str,), "model"),
    "learning_rate": (_number + (str,), "model"),
    "buffer_size": ((int,), "model"),
    "learning_starts": ((int,), "model"),
    "batch_size": ((int,), "model"),
    "tau": (_number, "model"),
    "gamma": (_number, "model"),
    "train_freq": ((int, list), "model"),
    "gradient_steps": ((int,), "model"),
    "ent_coef": (_number + (str,), "model"),
    "target_update_interval": ((int,), "model"),
    "target_entropy": (_number + (str,), "model"),
    "use_sde": ((bool,), "model"),
    "sde_sample_freq": ((int,), "model"),
    "use_sde_at_warmup": ((bool,), "model"),
    "policy_kwargs": ((dict, str), "model"),
    # VGCRL: q and its training
    "posterior": ((dict, str), "model"),
    "spectral_norm": (_number, "model"),
    "disc_learning_rate": (_number, "model"),
    "disc_batch_size": ((int, _none), "model"),
    "disc_gradient_steps": ((int,), "model"),
    # P-HER
    "n_sampled_goal": ((int,), "buffer"),
    "goal_selection_strategy": ((str,), "buffer"),
    "relabel": ((bool,), "buffer"),
    "relabel_latent": ((str,), "buffer"),
    # the latent-goal wrapper
    "prior": ((str,), "wrapper"),
    "latent_dim": ((int,), "wrapper"),
    "goal_indices": ((list, _none), "wrapper"),
    "goal_info_keys": ((list, _none), "wrapper"),
    "step_reward": ((str,), "wrapper"),
    # the run
    "n_timesteps": (_number, "run"),  # floats such as 1e6 are read as integers
    "n_envs": ((int,), "run"),
    "normalize": ((bool,), "run"),
    "env_kwargs": ((dict, str), "run"),
}
_DICT_KEYS = ("policy_kwargs", "posterior", "env_kwargs")
_SCHEDULE_KEYS = ("learning_rate",)


#: a user error in a hyperparameter file or override (kept as a name; it is :class:`UserError`)
HyperparamError = UserError


def parse_value(text: str) -> Any:
    """A value from the command line: rl-zoo's ``dict(...)``, Python's ``None``, or any YAML scalar, list or mapping."""
    text = text.strip()
    if text == "None":
        return None
    if text.startswith("dict("):
        return parse_dict_literal(text)
    return yaml.safe_load(text)


def parse_dict_literal(text: str) -> Dict[str, Any]:
    """``"dict(net_arch=[64, 64], family='gmm')"`` -> a dict, literals only (nothing is executed)."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args):
            raise ValueError("not a dict(...) call with keyword arguments")
        return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords if kw.arg is not None}
    except (SyntaxError, ValueError) as error:
        raise HyperparamError(f"cannot parse {text!r} as dict(key=literal, ...): {error}") from None


def parse_key_values(pairs: Optional[list], flag: str) -> Dict[str, Any]:
    """``["a:1", "b:[1, 2]"]`` -> ``{"a": 1, "b": [1, 2]}`` (rl-zoo's ``-params`` syntax)."""
    result: Dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition(":")
        if not sep or not key:
            raise HyperparamError(f"{flag}: expected key:value, got {pair!r}")
        try:
            result[key] = parse_value(value)
        except yaml.YAMLError as error:
            raise HyperparamError(f"{flag}: cannot parse the value of {key!r}: {value!r} ({error.__class__.__name__})") from None
    return result


def read_file(path: Optional[Union[str, pathlib.Path]] = None) -> Dict[str, Dict[str, Any]]:
    """The hyperparameter file: ``path``, or the one shipped in the package."""
    try:
        if path is None:
            text = importlib.resources.files("sb3_vgcrl.data").joinpath(DEFAULT_FILE).read_text()
            name = f"sb3_vgcrl/data/{DEFAULT_FILE}"
        else:
            text, name = pathlib.Path(path).read_text(), str(path)
        data = yaml.safe_load(text)
    except OSError as error:
        raise HyperparamError(f"-conf: cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise HyperparamError(f"-conf: {path} is not valid YAML: {error}") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise HyperparamError(f"-conf: {name} must map env ids to mappings of hyperparameters")
    return data


def close_matches(word: str, choices) -> str:
    matches = difflib.get_close_matches(word, list(choices), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(matches)}?)" if matches else ""


def entry_for(env_id: str, data: Dict[str, Dict[str, Any]], source: str) -> Dict[str, Any]:
    if env_id not in data:
        raise HyperparamError(f"--env: no entry for {env_id!r} in {source}{close_matches(env_id, data)}")
    return dict(data[env_id])


def _as_number(key: str, value: Any, types: Tuple[type, ...]) -> Any:
    """PyYAML reads ``1e-4`` and ``2e2`` as strings (YAML 1.1 wants ``1.0e-4``): read them as numbers.
    A float with an integral value is an int where the key takes integers (``2e2`` -> 200)."""
    if isinstance(value, str) and (float in types or int in types):
        try:
            value = float(value)
        except ValueError:
            return value
    if isinstance(value, float) and value.is_integer() and int in types and (float not in types or key == "n_timesteps"):
        value = int(value)
    return value


def check(hyperparams: Dict[str, Any], where: str) -> Dict[str, Any]:
    """Check every key and type; parse ``dict(...)`` strings and numbers written as strings.

    :return: a checked copy.
    """
    checked: Dict[str, Any] = {}
    for key, value in hyperparams.items():
        if key not in KEYS:
            raise HyperparamError(f"{where}: unknown hyperparameter {key!r}{close_matches(key, KEYS)}")
        types, _ = KEYS[key]
        if key in _DICT_KEYS and isinstance(value, str):
            value = parse_dict_literal(value)
        value = _as_number(key, value, types)
        if key in _SCHEDULE_KEYS and isinstance(value, str) and parse_schedule(value) is None:
            raise HyperparamError(f"{where}: {key!r} must be a number or rl-zoo's lin_<initial value>, got {value!r}")
        if key == "train_freq" and isinstance(value, list):
            if not (len(value) == 2 and isinstance(value[0], int) and not isinstance(value[0], bool) and value[0] >= 1
                    and value[1] in ("step", "episode")):
                raise HyperparamError(f"{where}: 'train_freq' must be an integer or [n, step|episode], got {value!r}")
        wrong_bool = isinstance(value, bool) and bool not in types
        if wrong_bool or not isinstance(value, types):
            allowed = " or ".join("null" if t is _none else t.__name__ for t in types)
            raise HyperparamError(f"{where}: {key!r} must be {allowed}, got {type(value).__name__} {value!r}")
        checked[key] = value
    return checked


def split_hyperparams(hyperparams: Dict[str, Any]) -> Dict[str, Dict[str, Any]]:
    """Group checked hyperparameters by consumer: ``model``, ``buffer``, ``wrapper``, ``run``."""
    groups: Dict[str, Dict[str, Any]] = {"model": {}, "buffer": {}, "wrapper": {}, "run": {}}
    for key, value in hyperparams.items():
        groups[KEYS[key][1]][key] = value
    return groups


def _prefixed_value(text: str, prefix: str) -> Optional[float]:
    """``v`` of ``"<prefix>_<v>"`` when v is a number > 0, else None (rl-zoo's ``lin_3e-4``, SAC's ``auto_0.1``)."""
    kind, sep, initial = text.partition("_")
    if kind != prefix or not sep:
        return None
    try:
        value = float(initial)
    except ValueError:
        return None
    return value if value > 0 else None


def parse_schedule(text: str) -> Optional[float]:
    """The initial value of rl-zoo's ``"lin_<value>"`` (a linear decay to 0), else None."""
    return _prefixed_value(text, "lin")


def model_arguments(model_hyperparams: Dict[str, Any]) -> Dict[str, Any]:
    """The model group of checked hyperparameters as VGCRLSAC's keyword arguments, converted as
    rl-zoo converts them: ``lin_<v>`` -> a linear schedule from v to 0, ``train_freq`` lists -> tuples."""
    arguments = dict(model_hyperparams)
    for key in _SCHEDULE_KEYS:
        if isinstance(arguments.get(key), str):
            arguments[key] = LinearSchedule(parse_schedule(arguments[key]), 0.0, 1.0)
    if isinstance(arguments.get("train_freq"), list):
        arguments["train_freq"] = tuple(arguments["train_freq"])
    return arguments


def check_ranges(hyperparams: Dict[str, Any]) -> None:
    """Value ranges of checked hyperparameters (types are :func:`check`'s); the rest (q's
    choices, P-HER options, dims) is checked by the wrapper and the model as they are built.

    :raises ValueError: naming the key, the value and the allowed range.
    """
    h = hyperparams
    for key in ("n_timesteps", "n_envs", "batch_size", "buffer_size", "target_update_interval"):
        if key in h:
            check_int(key, h[key], minimum=1)
    if "learning_starts" in h:
        check_int("learning_starts", h["learning_starts"], minimum=0)
    if "gradient_steps" in h and h["gradient_steps"] != -1:
        check_int("gradient_steps", h["gradient_steps"], minimum=1)
    if "gamma" in h:
        check_number("gamma", h["gamma"], minimum=0.0, maximum=1.0)
    if "tau" in h:
        check_number("tau", h["tau"], minimum=0.0, maximum=1.0, strict_minimum=True)
    for key in ("learning_rate", "disc_learning_rate"):
        if key in h and not isinstance(h[key], str):
            check_number(key, h[key], minimum=0.0, strict_minimum=True)
    if isinstance(h.get("train_freq"), int):
        check_int("train_freq", h["train_freq"], minimum=1)
    ent_coef = h.get("ent_coef")
    if isinstance(ent_coef, str):
        if ent_coef != "auto" and _prefixed_value(ent_coef, "auto") is None:
            raise ValueError(f"ent_coef: must be a number > 0, 'auto' or 'auto_<initial value > 0>', got {ent_coef!r}")
    elif ent_coef is not None:
        check_number("ent_coef", ent_coef, minimum=0.0, strict_minimum=True)
    net_arch = (h.get("policy_kwargs") or {}).get("net_arch")
    if net_arch is not None:
        layers = list(net_arch.values()) if isinstance(net_arch, dict) else [net_arch]
        for sizes in layers:
            if not isinstance(sizes, list) or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1
                                                      for n in sizes):
                raise ValueError(f"policy_kwargs.net_arch: layer sizes must be integers >= 1 "
                                 f"(a list, or a dict of lists for pi and qf), got {net_arch!r}")
