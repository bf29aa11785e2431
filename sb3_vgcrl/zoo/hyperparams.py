"""A run's configuration, resolved once: the rl-zoo-style file's entry, then ``-params``, checked in one pass.

:func:`resolve` is the one way in (train, sweep, tune and the preset entry points call it); :func:`resolve_saved`
reads what a run recorded (``config.yml``). :data:`KEYS` lists every key with its allowed types and
:func:`split_hyperparams` sends each to its consumer (wrapper, model, run); rl-zoo's ``"dict(a=1)"`` strings are
parsed as Python literals. The algorithm and the wrapper keep their own argument checks for Python users.
"""

import ast
import collections.abc
import copy
import dataclasses
import importlib
import inspect
import pathlib
import sys
import types
import typing
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym
import torch as th
import yaml
from stable_baselines3.common.utils import LinearSchedule

from sb3_vgcrl.buffer import PosteriorHerReplayBuffer
from sb3_vgcrl.checks import UserError, check_int, check_number, load_class
from sb3_vgcrl.metra import MetraConfig
from sb3_vgcrl.posterior import PosteriorConfig
from sb3_vgcrl.priors import make_prior
from sb3_vgcrl.renames import renamed_hyperparameters
from sb3_vgcrl.vgcrl_sac import POSTERIOR_SETTINGS, VGCRLSAC, check_sac_options
from sb3_vgcrl.wrapper import LatentGoalWrapper
from sb3_vgcrl.zoo.conf_files import DEFAULT_FILE, close_matches, entry_for, read_file, shipped_conf_name, uses_default_entry

_number = (int, float)
_none = type(None)

# Parameters of the consumers that are not hyperparameters: the train command's flags set them
# (seed, device, verbose, tensorboard_log), the model builds them (the buffer's spaces, size and
# env), or YAML cannot write them (action_noise, classes).
_NOT_KEYS = {
    "model": {"env", "replay_buffer_class", "replay_buffer_kwargs", "_init_setup_model", "action_noise",
              "tensorboard_log", "verbose", "seed", "device"},
    "buffer": {"buffer_size", "observation_space", "action_space", "env", "device", "n_envs",
               "optimize_memory_usage", "handle_timeout_termination"},
    "wrapper": {"env"},
}
#: the train command's own keys (not arguments of a class)
RUN_KEYS: Dict[str, Tuple[type, ...]] = {
    "n_timesteps": _number,  # floats such as 1e6 are read as integers
    "n_envs": (int,),
    "normalize": (bool, dict, str),  # rl-zoo's "dict(norm_obs=True, norm_reward=False)" too
    "env_kwargs": (dict, str),
    "env_wrapper": (str, list, dict),  # rl-zoo's: "module.Class", a list of them, or {"module.Class": kwargs}
    "callback": (str, list, dict),  # the same forms, SB3 callbacks added to train's
}
#: VecNormalize's options that ``normalize: dict(...)`` may set (the policy's observation is normalised; q reads raw goals)
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")


def yaml_types(annotation: Any) -> Tuple[type, ...]:
    """The YAML value types that can stand for a parameter of this annotation: ``float`` takes
    ints too, dicts take rl-zoo's ``"dict(...)"`` strings, tuples and sequences YAML lists, a
    schedule (a callable) rl-zoo's ``"lin_<v>"``; other classes none."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return tuple(dict.fromkeys(t for arg in typing.get_args(annotation) for t in yaml_types(arg)))
    if annotation is float:
        return _number
    if annotation in (int, str, bool, _none):
        return (annotation,)
    if annotation is dict or origin is dict:
        return (dict, str)
    if annotation is tuple or origin in (tuple, collections.abc.Sequence):
        return (list,)
    if origin is collections.abc.Callable:
        return (str,)
    return ()


def init_parameters(cls: type) -> Dict[str, inspect.Parameter]:
    """The named parameters of ``cls.__init__``, and of its bases' while an ``__init__`` passes ``**kwargs`` on."""
    parameters: Dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        signature = inspect.signature(klass.__init__)  # type: ignore[misc]
        for name, parameter in list(signature.parameters.items())[1:]:
            if parameter.kind not in (parameter.VAR_KEYWORD, parameter.VAR_POSITIONAL):
                parameters.setdefault(name, parameter)
        if not any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values()):
            break
    return parameters


def _key_table() -> Dict[str, Tuple[Tuple[type, ...], str]]:
    table: Dict[str, Tuple[Tuple[type, ...], str]] = {}
    for consumer, cls in (("model", VGCRLSAC), ("buffer", PosteriorHerReplayBuffer), ("wrapper", LatentGoalWrapper)):
        for name, parameter in init_parameters(cls).items():
            allowed = yaml_types(parameter.annotation)
            if name not in _NOT_KEYS[consumer] and allowed:
                table[name] = (allowed, consumer)
    table.update({key: (allowed, "run") for key, allowed in RUN_KEYS.items()})
    return table


#: key -> (allowed YAML types, consumer), read off the signatures of VGCRLSAC (and SAC, which it
#: passes ``**kwargs`` to), PosteriorHerReplayBuffer and LatentGoalWrapper, plus :data:`RUN_KEYS`.
#: Consumers: "model" (VGCRLSAC argument), "buffer" (replay_buffer_kwargs), "wrapper"
#: (LatentGoalWrapper argument), "run" (the train command).
KEYS: Dict[str, Tuple[Tuple[type, ...], str]] = _key_table()
_DICT_KEYS = tuple(key for key, (allowed, _) in KEYS.items() if dict in allowed)
_SCHEDULE_KEYS = ("learning_rate", "posterior_learning_rate")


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


#: torch classes rl-zoo's files name in ``policy_kwargs`` (``activation_fn=nn.Tanh``), read through this
#: table, never ``eval``: the name is kept as written (config.yml stays YAML) and made a class for the model.
TORCH_NAMES: Dict[str, type] = {
    **{f"nn.{name}": getattr(th.nn, name) for name in (
        "ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Mish", "SELU", "ReLU6", "Hardtanh",
        "Identity")},
    **{f"th.optim.{name}": getattr(th.optim, name) for name in ("Adam", "AdamW", "RMSprop", "SGD")},
}
_ALIASES = {"torch.nn.": "nn.", "th.nn.": "nn.", "torch.optim.": "th.optim.", "optim.": "th.optim."}
#: the policy_kwargs that take a torch name
_TORCH_NAME_KEYS = ("activation_fn", "optimizer_class")


def torch_name(text: str) -> Optional[str]:
    """The :data:`TORCH_NAMES` key a dotted name stands for (``torch.nn.Tanh`` -> ``nn.Tanh``), else None."""
    for alias, canonical in _ALIASES.items():
        if text.startswith(alias):
            text = canonical + text[len(alias):]
            break
    return text if text in TORCH_NAMES else None


def torch_class(key: str, value: Any) -> type:
    """The class of a ``policy_kwargs`` torch name (``"nn.Tanh"``; :data:`TORCH_NAMES`).

    :raises UserError: any other value, naming ``policy_kwargs.<key>`` and the allowed names."""
    name = torch_name(value) if isinstance(value, str) else None
    if name is None:
        raise HyperparamError(f"policy_kwargs.{key}: {value!r} is not a name this package reads; allowed: {', '.join(TORCH_NAMES)}")
    return TORCH_NAMES[name]


def _literal(node: ast.AST) -> Any:
    """A literal, a nested ``dict(k=...)`` call, or a dotted torch name from :data:`TORCH_NAMES` (as its name)."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
        return {kw.arg: _literal(kw.value) for kw in node.keywords if kw.arg is not None}
    if isinstance(node, ast.Attribute):
        dotted = ast.unparse(node)
        name = torch_name(dotted)
        if name is None:
            raise ValueError(f"{dotted} is not a name this package reads; allowed: {', '.join(TORCH_NAMES)}")
        return name
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_literal(element) for element in node.elts]
    if isinstance(node, ast.Dict):
        return {ast.literal_eval(k): _literal(v) for k, v in zip(node.keys, node.values) if k is not None}
    return ast.literal_eval(node)


def parse_dict_literal(text: str) -> Dict[str, Any]:
    """``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"`` -> a dict of literals, nested ``dict(...)`` calls and
    the torch names of :data:`TORCH_NAMES` (kept as names); nothing is executed."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args):
            raise ValueError("not a dict(...) call with keyword arguments")
        return _literal(node)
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
    for key, value in renamed_hyperparameters(hyperparams, where).items():
        if key not in KEYS:
            raise HyperparamError(f"{where}: unknown hyperparameter {key!r}{close_matches(key, KEYS)}")
        types, _ = KEYS[key]
        if (key in _DICT_KEYS or key == "normalize") and isinstance(value, str) and value.strip().startswith("dict("):
            value = parse_dict_literal(value)
        value = _as_number(key, value, types)
        if key in _SCHEDULE_KEYS and isinstance(value, str) and parse_schedule(value) is None:
            raise HyperparamError(f"{where}: {key!r} must be a number or rl-zoo's lin_<initial value>, got {value!r}")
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


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One env's hyperparameters, checked once and split by consumer (rl-zoo's
    ``_preprocess_hyperparams``); the train command, runs and metrics receive this, not the file's dict.

    :param n_timesteps: the budget in env steps (None where a file gives none).
    :param model: VGCRLSAC's keyword arguments as written (``lin_`` strings kept; see :meth:`model_arguments`).
    :param buffer: PosteriorHerReplayBuffer's (``replay_buffer_kwargs``).
    :param wrapper: LatentGoalWrapper's.
    :param env_kwargs: ``gym.make``'s.
    :param normalize: VecNormalize of the policy's observation: False, True, or its options (:data:`NORMALIZE_KEYS`).
    :param env_wrapper: rl-zoo's env wrappers (``"module.Class"``, lists, ``{name: kwargs}``), applied to the env
        inside the LatentGoalWrapper; ``callback``: SB3 callbacks in the same forms, added to train's.
    """

    n_timesteps: Optional[int] = None
    n_envs: int = 1
    normalize: Union[bool, Dict[str, Any]] = False
    env_kwargs: Dict[str, Any] = dataclasses.field(default_factory=dict)
    model: Dict[str, Any] = dataclasses.field(default_factory=dict)
    buffer: Dict[str, Any] = dataclasses.field(default_factory=dict)
    wrapper: Dict[str, Any] = dataclasses.field(default_factory=dict)
    env_wrapper: Any = None
    callback: Any = None

    @classmethod
    def from_hyperparams(cls, hyperparams: Dict[str, Any], where: str = "hyperparameters") -> "RunConfig":
        """Check keys and types (see :func:`check`) and split them.

        :raises UserError: an unknown key or a wrong type, naming ``where``.
        """
        groups = split_hyperparams(check(hyperparams, where))
        run = groups["run"]
        n_timesteps = run.get("n_timesteps")
        return cls(n_timesteps=None if n_timesteps is None else int(n_timesteps), n_envs=run.get("n_envs", 1),
                   normalize=run.get("normalize", False), env_kwargs=dict(run.get("env_kwargs", {})),
                   model=groups["model"], buffer=groups["buffer"], wrapper=groups["wrapper"],
                   env_wrapper=run.get("env_wrapper"), callback=run.get("callback"))

    def hyperparams(self) -> Dict[str, Any]:
        """The flat mapping, keys sorted, as config.yml records it (it reads back to an equal config)."""
        run: Dict[str, Any] = {"n_envs": self.n_envs, "normalize": self.normalize, "env_kwargs": dict(self.env_kwargs)}
        run.update({key: value for key, value in (("env_wrapper", self.env_wrapper), ("callback", self.callback))
                    if value is not None})
        if self.n_timesteps is not None:
            run["n_timesteps"] = self.n_timesteps
        return dict(sorted({**self.model, **self.buffer, **self.wrapper, **run}.items()))

    def model_arguments(self) -> Dict[str, Any]:
        """VGCRLSAC's keyword arguments, converted as rl-zoo converts them (:func:`model_arguments`),
        with ``replay_buffer_kwargs`` (``policy`` included; the caller pops it)."""
        arguments = model_arguments(self.model)
        if self.buffer:
            arguments["replay_buffer_kwargs"] = dict(self.buffer)
        return arguments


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
    arguments = copy.deepcopy(model_hyperparams)  # SB3 writes into policy_kwargs: keep the config as read
    for key in _SCHEDULE_KEYS:
        if isinstance(arguments.get(key), str):
            initial = parse_schedule(arguments[key])
            assert initial is not None, "check() admits lin_<v> strings only"
            arguments[key] = LinearSchedule(initial, 0.0, 1.0)
    if isinstance(arguments.get("train_freq"), list):
        arguments["train_freq"] = tuple(arguments["train_freq"])
    policy_kwargs = arguments.get("policy_kwargs") or {}
    for key in _TORCH_NAME_KEYS:
        if isinstance(policy_kwargs.get(key), str):
            policy_kwargs[key] = torch_class(key, policy_kwargs[key])
    return arguments


def class_specs(key: str, value: Any) -> List[Tuple[str, Dict[str, Any]]]:
    """rl-zoo's ``env_wrapper`` / ``callback`` value as ``[("module.Class", kwargs), ...]``: a name, a list of
    names or one-entry mappings, or a mapping of names to kwargs.

    :raises ValueError: any other shape, naming the key."""
    items = value if isinstance(value, list) else [value]
    specs: List[Tuple[str, Dict[str, Any]]] = []
    for item in items:
        if isinstance(item, str) and "." in item:
            specs.append((item, {}))
        elif isinstance(item, dict) and all(isinstance(k, str) and "." in k and isinstance(v, (dict, type(None)))
                                            for k, v in item.items()):
            specs += [(name, dict(kwargs or {})) for name, kwargs in item.items()]
        else:
            raise ValueError(f"{key}: each entry must be 'module.Class' or {{'module.Class': {{kwargs}}}}, got {item!r}")
    return specs


def load_classes(key: str, value: Any) -> List[Tuple[type, Dict[str, Any]]]:
    """rl-zoo's ``env_wrapper`` / ``callback`` value (None: none) as imported classes with their kwargs."""
    return [(load_class(name, key), kwargs) for name, kwargs in class_specs(key, value)] if value else []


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
    if isinstance(h.get("normalize"), dict):
        unknown = sorted(set(h["normalize"]) - set(NORMALIZE_KEYS))
        if unknown:
            raise ValueError(f"normalize: unknown VecNormalize option(s) {unknown}; allowed: {', '.join(NORMALIZE_KEYS)}")
    elif isinstance(h.get("normalize"), str):
        raise ValueError(f"normalize: must be true, false or dict(norm_obs=..., norm_reward=...), got {h['normalize']!r}")
    for key in ("env_wrapper", "callback"):
        if key in h:
            class_specs(key, h[key])
    if "stats_window_size" in h:
        check_int("stats_window_size", h["stats_window_size"], minimum=1)
    check_sac_options(h.get("n_steps", 1), h.get("optimize_memory_usage", False))
    if "gradient_steps" in h and h["gradient_steps"] != -1:
        check_int("gradient_steps", h["gradient_steps"], minimum=1)
    if "gamma" in h:
        check_number("gamma", h["gamma"], minimum=0.0, maximum=1.0)
    if "tau" in h:
        check_number("tau", h["tau"], minimum=0.0, maximum=1.0, strict_minimum=True)
    for key in ("learning_rate", "posterior_learning_rate"):
        if key in h and not isinstance(h[key], str):
            check_number(key, h[key], minimum=0.0, strict_minimum=True)
    train_freq = h.get("train_freq")
    if isinstance(train_freq, list):
        if not (len(train_freq) == 2 and isinstance(train_freq[0], int) and not isinstance(train_freq[0], bool)
                and train_freq[0] >= 1 and train_freq[1] in ("step", "episode")):
            raise ValueError(f"train_freq: must be an integer >= 1 or [n >= 1, step|episode], got {train_freq!r}")
    elif train_freq is not None:
        check_int("train_freq", train_freq, minimum=1)
    ent_coef = h.get("ent_coef")
    if isinstance(ent_coef, str):
        if ent_coef != "auto" and _prefixed_value(ent_coef, "auto") is None:
            raise ValueError(f"ent_coef: must be a number > 0, 'auto' or 'auto_<initial value > 0>', got {ent_coef!r}")
    elif ent_coef is not None:
        check_number("ent_coef", ent_coef, minimum=0.0, strict_minimum=True)
    for key in _TORCH_NAME_KEYS:
        value = (h.get("policy_kwargs") or {}).get(key)
        if value is not None:
            torch_class(key, value)
    net_arch = (h.get("policy_kwargs") or {}).get("net_arch")
    if net_arch is not None:
        layers = list(net_arch.values()) if isinstance(net_arch, dict) else [net_arch]
        for sizes in layers:
            if not isinstance(sizes, list) or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1
                                                      for n in sizes):
                raise ValueError(f"policy_kwargs.net_arch: layer sizes must be integers >= 1 "
                                 f"(a list, or a dict of lists for pi and qf), got {net_arch!r}")


def import_gym_packages(modules: Sequence[str]) -> None:
    """Import the modules of ``--gym-packages`` (they register their envs).

    :raises UserError: one that cannot be imported, with the reason."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise UserError(f"--gym-packages: cannot import {module!r}: {error}") from None


def resolve(env_id: str, conf_file: Optional[str] = None, overrides: Optional[Dict[str, Any]] = None,
            env_kwargs: Optional[Dict[str, Any]] = None, n_timesteps: Optional[int] = None,
            flags: Tuple[str, str] = ("-params", "--env"), gym_packages: Sequence[str] = ()) -> RunConfig:
    """The run's configuration, checked before any env is built: ``env_id``'s entry in ``conf_file`` (default: the
    shipped file), ``overrides`` over it (keys replaced whole, as ``-params``), ``env_kwargs`` merged over its
    ``env_kwargs`` (as ``--env-kwargs``) and ``n_timesteps`` as the budget (as ``-n``).

    :param flags: how the errors name the overrides and the env id (the command line's flags by default).
    :param gym_packages: modules to import first (``--gym-packages``: they register env ids).
    :raises UserError: an unknown env id, key or value, naming it.
    """
    overrides_flag, env_flag = flags
    import_gym_packages(gym_packages)
    if env_id not in gym.registry:
        raise UserError(f"{env_flag}: unknown environment id {env_id!r}{close_matches(env_id, gym.registry)}")
    shipped = DEFAULT_FILE if conf_file is None else shipped_conf_name(conf_file)
    source = f"the package's {shipped}" if shipped else str(conf_file)
    data = read_file(conf_file)
    hyperparams = check(entry_for(env_id, data, source), where=f"{source} [{env_id}]")
    if uses_default_entry(env_id, data):
        print(f"{env_flag} {env_id}: no entry in {source}; using its 'default' entry (g = the whole observation, "
              f"or a GoalEnv's achieved_goal)", file=sys.stderr)
    given = check(dict(overrides or {}), where=overrides_flag)
    hyperparams = {**without_vgcrl_keys(hyperparams, given, f"{source} [{env_id}]"), **given}
    hyperparams["env_kwargs"] = {**hyperparams.get("env_kwargs", {}), **(env_kwargs or {})}
    if n_timesteps is not None:
        hyperparams["n_timesteps"] = n_timesteps
    if "n_timesteps" not in hyperparams:
        raise UserError(f"{source} [{env_id}]: missing required hyperparameter 'n_timesteps'")
    config = RunConfig.from_hyperparams(hyperparams, where=f"{source} [{env_id}]")
    check_values(config)
    check_learning_starts(env_id, config)
    return config


#: an entry's keys for VGCRL's q and P-HER, which METRA's objective has no use for (VGCRLSAC refuses them with it)
VGCRL_ONLY_KEYS = (*POSTERIOR_SETTINGS, "n_sampled_goal", "relabel", "relabel_latent")


def without_vgcrl_keys(entry: Dict[str, Any], overrides: Dict[str, Any], where: str) -> Dict[str, Any]:
    """``entry`` without its q and P-HER keys (:data:`VGCRL_ONLY_KEYS`) when ``overrides`` switch it to METRA's
    objective (``objective: metra`` over a preset written for VGCRL), with a note on stderr naming them; the
    same keys given in ``overrides`` stay, and the model refuses them."""
    if overrides.get("objective", entry.get("objective", "vgcrl")) != "metra" or entry.get("objective") == "metra":
        return entry
    dropped = [key for key in VGCRL_ONLY_KEYS if key in entry and key not in overrides]
    if dropped:
        print(f"objective metra: leaving out {where}'s {', '.join(dropped)} (q's and P-HER's settings: METRA has no q "
              f"and relabels nothing)", file=sys.stderr)
    return {key: value for key, value in entry.items() if key not in dropped}


#: what a loaded model cannot change (``-i`` with ``-params``): its networks, its entropy coefficient's form, its
#: env's spaces and its buffer; the wrapper's and the buffer's keys are refused too (see :func:`changeable_on_load`)
FIXED_ON_LOAD = ("policy", "policy_kwargs", "objective", "metra", "posterior", "spectral_norm", "ent_coef", "use_sde",
                 "buffer_size", "n_envs", "normalize", "env_wrapper")


def changeable_on_load(overrides: Dict[str, Any], flag: str = "-params") -> Dict[str, Any]:
    """``overrides`` checked (:func:`check`) for a model that is loaded to continue (rl-zoo3's ``-i``): SAC's and
    q's training settings (learning rates, batch sizes, gradient steps, gamma, tau, ...) and ``callback``.

    :raises UserError: naming every key a loaded model cannot change (:data:`FIXED_ON_LOAD`, the wrapper's and
        the buffer's keys).
    """
    checked = check(overrides, where=flag)
    fixed = [key for key in checked if key in FIXED_ON_LOAD or KEYS[key][1] in ("wrapper", "buffer")]
    if fixed:
        raise UserError(f"{flag}: {', '.join(fixed)} cannot change on a loaded model (-i): they shape its networks, "
                        f"its env's spaces or its replay buffer; start a new run without -i to change them")
    return checked


def resolve_saved(path: pathlib.Path, env_kwargs: Optional[Dict[str, Any]] = None,
                  n_timesteps: Optional[int] = None, overrides: Optional[Dict[str, Any]] = None) -> RunConfig:
    """The configuration a run recorded (its ``<Env>/config.yml``; keys and types checked again, values as they
    were checked when it started), with ``env_kwargs`` merged over its own, ``n_timesteps`` as the budget and
    ``overrides`` (checked keys, as :func:`changeable_on_load` returns them) over its values."""
    hyperparams = {**yaml.safe_load(path.read_text()), **(overrides or {})}
    if env_kwargs:
        hyperparams["env_kwargs"] = {**(hyperparams.get("env_kwargs") or {}), **env_kwargs}
    if n_timesteps is not None:
        hyperparams["n_timesteps"] = n_timesteps
    return RunConfig.from_hyperparams(hyperparams, where=str(path))


def for_eval_env(config: RunConfig, eval_env_kwargs: Optional[List[str]]) -> RunConfig:
    """The eval env's configuration: ``config`` with ``--eval-env-kwargs`` (``KEY:VALUE`` pairs) over its env_kwargs."""
    extra = parse_key_values(eval_env_kwargs, "--eval-env-kwargs")
    return dataclasses.replace(config, env_kwargs={**config.env_kwargs, **extra}) if extra else config


def check_learning_starts(env_id: str, config: RunConfig) -> None:
    """P-HER samples finished episodes only: SAC's first update needs one in every env. A budget at or
    below ``learning_starts`` runs no gradient step: a warning names both."""
    episode_steps = config.env_kwargs.get("max_episode_steps") or gym.spec(env_id).max_episode_steps
    n_envs = config.n_envs
    learning_starts = config.model.get("learning_starts", 100)  # SAC's default
    if episode_steps is not None and learning_starts < episode_steps * n_envs:
        raise UserError(
            f"learning_starts: must be at least {episode_steps * n_envs} (episodes of {episode_steps} steps in "
            f"{n_envs} env(s); P-HER samples finished episodes only), got {learning_starts}"
        )
    if config.n_timesteps is not None and config.n_timesteps <= learning_starts:
        print(f"warning: n_timesteps {config.n_timesteps} <= learning_starts {learning_starts}: the run collects "
              f"transitions only, with no gradient step", file=sys.stderr)


def check_values(config: RunConfig) -> None:
    """Value checks that need no env (the prior, q's choices, counts). The rest (P-HER options,
    scales, dims) is checked by the wrapper and the model as they are built, before training."""
    try:
        prior = make_prior(config.wrapper.get("prior", "uniform"), config.wrapper.get("latent_dim", 2))
        if config.model.get("objective", "vgcrl") == "metra":
            MetraConfig.from_any(config.model.get("metra"))
        else:
            PosteriorConfig.from_any(config.model.get("posterior")).check_choices(prior)
        check_ranges(config.hyperparams())
    except (ValueError, TypeError) as error:
        raise UserError(str(error)) from None
