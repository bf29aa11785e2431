"""Weights & Biases tracking for ``train --track`` (rl_zoo3's flags and meaning).

    python -m sb3_vgcrl.train --env Ant-v4 --track --wandb-project-name vgcrl -tags ant sn
    WANDB_MODE=offline python -m sb3_vgcrl.train --env Ant-v4 --track     # no account: a local run folder

A tracked run sends its flags and resolved hyperparameters (the W&B config), every record of SB3's logger at
its env step, and its files when it ends (model, ``evaluations.npz``, config, args, command, learning curve); the
W&B run lives in ``<run folder>/wandb`` and ``--resume`` continues it. ``wandb`` is the ``track`` extra.
"""

# Decision: metrics reach W&B through an SB3 KVWriter added to the model's logger, not through
# sync_tensorboard as in rl_zoo3: the same numbers, without TensorBoard files to watch, and the
# -tb flag stays the user's.

import argparse
import configparser
import netrc
import os
import pathlib
import urllib.parse
import uuid
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import stable_baselines3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.checks import UserError


def _wandb() -> Any:
    """The ``wandb`` module, or None without the [track] extra. Imported on use: it takes about half a
    second, which every command line would pay otherwise."""
    try:
        import wandb
    except ImportError:
        return None
    return wandb

#: the run's files sent to W&B when it ends (globs below the run folder; ``{env}``: the env id)
TRACKED_FILES = ("{env}.zip", "evaluations.npz", "learning_curve.png", "{env}/*.yml", "{env}/command.txt")
RUN_ID_FILE = "wandb_run_id.txt"


def add_tracking_flags(parser: argparse.ArgumentParser) -> None:
    """rl_zoo3's ``--track``, ``--wandb-project-name``, ``--wandb-entity`` and ``-tags``."""
    parser.add_argument("--track", action="store_true", help="track the run with Weights & Biases (the track extra)")
    parser.add_argument("--wandb-project-name", default="sb3", help="the W&B project (rl_zoo3's default: sb3)")
    parser.add_argument("--wandb-entity", default=None, help="the W&B entity (team) of the project")
    parser.add_argument("-tags", "--wandb-tags", nargs="+", default=[], help="tags of the W&B run, e.g. -tags ant sn")


def check_tracking(args: argparse.Namespace) -> None:
    """With ``--track``, wandb must import and find a login (before any folder is made).

    :raises UserError: one line saying how to install it, or how to log in.
    """
    if not getattr(args, "track", False):
        return
    if _wandb() is None:
        raise UserError("--track: needs Weights & Biases; install it with pip install -e \".[track]\" "
                        "(or pip install wandb)")
    if not wandb_login_found():
        host = _wandb_host()
        raise UserError(f"--track: no W&B login found (no WANDB_API_KEY, no {host} entry in ~/.netrc or $NETRC, no "
                        f"api_key in W&B's settings); run wandb login first, or set WANDB_MODE=offline to keep the run local")


def _wandb_host() -> str:
    return urllib.parse.urlsplit(os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")).netloc


def wandb_login_found() -> bool:
    """Whether ``wandb.init`` will find credentials without asking: W&B's documented sources, read here without
    contacting the server (``WANDB_MODE`` offline or disabled needs none; ``WANDB_API_KEY`` or
    ``WANDB_IDENTITY_TOKEN_FILE``; the host's entry in ``$NETRC``, ``~/.netrc`` or ``~/_netrc``; an ``api_key`` in
    W&B's settings files). ``wandb login`` writes the netrc entry."""
    if os.environ.get("WANDB_MODE", "").lower() in ("offline", "disabled", "dryrun"):
        return True
    if os.environ.get("WANDB_API_KEY") or os.environ.get("WANDB_IDENTITY_TOKEN_FILE"):
        return True
    netrc_files = [os.environ["NETRC"]] if os.environ.get("NETRC") else ["~/.netrc", "~/_netrc"]
    for name in netrc_files:
        try:
            if netrc.netrc(os.path.expanduser(name)).authenticators(_wandb_host()):
                return True
        except (OSError, netrc.NetrcParseError):
            continue
    config_dir = os.environ.get("WANDB_CONFIG_DIR", os.path.join(os.path.expanduser("~"), ".config", "wandb"))
    for settings in (os.path.join(config_dir, "settings"), os.path.join("wandb", "settings")):
        parser = configparser.ConfigParser()
        try:
            parser.read(settings)
        except configparser.Error:
            continue
        if parser.has_option("default", "api_key"):
            return True
    return False


class WandbOutputFormat(KVWriter):
    """An SB3 logger output that sends each record's numbers to the W&B run at ``step`` (env steps)."""

    def __init__(self, run: Any) -> None:
        self.run = run

    def write(self, key_values: Dict[str, Any], key_excluded: Dict[str, Tuple[str, ...]],
              step: int = 0) -> None:
        numbers = {key: float(value) for key, value in key_values.items()
                   if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)}
        if numbers:
            self.run.log(numbers, step=int(step))

    def close(self) -> None:
        pass


class TrackingCallback(BaseCallback):
    """Starts (or, on ``--resume``, continues) the W&B run when training starts and adds
    :class:`WandbOutputFormat` to the model's logger; :meth:`finish` sends the run's files."""

    def __init__(self, run_folder: pathlib.Path, env_id: str, args: argparse.Namespace,
                 hyperparams: Dict[str, Any]) -> None:
        super().__init__()
        self.run_folder, self.env_id = pathlib.Path(run_folder), env_id
        self.args, self.hyperparams = args, hyperparams
        self.run: Optional[Any] = None

    def _on_training_start(self) -> None:
        id_file = self.run_folder / self.env_id / RUN_ID_FILE
        run_id = id_file.read_text().strip() if id_file.is_file() else uuid.uuid4().hex[:8]
        with atomic_open(id_file, "w") as file:
            file.write(run_id + "\n")
        self.run = _wandb().init(
            id=run_id, resume="allow", dir=str(self.run_folder),
            name=f"{self.env_id}__vgcrl_sac__{self.args.seed}__{self.run_folder.name}",
            project=self.args.wandb_project_name, entity=self.args.wandb_entity,
            tags=[*self.args.wandb_tags, f"v{stable_baselines3.__version__}"],
            config={**vars(self.args), "hyperparams": self.hyperparams})
        self.model.logger.output_formats.append(WandbOutputFormat(self.run))

    def _on_step(self) -> bool:
        return True

    def finish(self) -> None:
        """Send the run's files (see :data:`TRACKED_FILES`) and close the W&B run."""
        if self.run is None:
            return
        for pattern in TRACKED_FILES:
            for path in sorted(self.run_folder.glob(pattern.format(env=self.env_id))):
                self.run.save(str(path), base_path=str(self.run_folder), policy="now")
        self.run.finish()
        self.run = None


def finish_tracking(callbacks: List[Any]) -> None:
    """:meth:`TrackingCallback.finish` of the tracking callback among ``callbacks``, if there is one."""
    for callback in callbacks:
        if isinstance(callback, TrackingCallback):
            callback.finish()
