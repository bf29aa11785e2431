"""What the commands share: the flags that find a run, one way to exit on a user error, and the
``sb3-vgcrl`` console script.

    sb3-vgcrl train --env WindyPointMass2D-v0      (the same as python -m sb3_vgcrl.train ...)
    sb3-vgcrl enjoy | evaluate | plot | experts ...
"""

import argparse
import importlib
import signal
import sys
import warnings
from typing import Any, Callable, List, Optional

from sb3_vgcrl.checks import UserError, check_int_flags
from sb3_vgcrl.zoo.hyperparams import import_gym_packages
from sb3_vgcrl.zoo.runs import ALGO, TrainedRun, checkpoint_step, load_run, quiet_upstream_warnings, run_folder

#: what ``sb3-vgcrl --help`` says above the commands (the module's docstring is for readers of the code)
CONSOLE_HELP = """Variational goal-conditioned RL (VGCRL) for Stable-Baselines3: train, watch, evaluate, plot, sweep
and tune. Each command is also python -m sb3_vgcrl.<command>.

    sb3-vgcrl train --env Ant-v4 -n 200000             train with the shipped hyperparameters
    sb3-vgcrl enjoy --env Ant-v4 --sweep 8 --video     watch skills
    sb3-vgcrl evaluate --env Ant-v4 --json ant.json    F, LGR(z), LGR_v(s), coverage"""

COMMANDS = {
    "train": "train VGCRL-SAC from the hyperparameter file",
    "enjoy": "run a trained agent for chosen latents; print intrinsic returns; write a video",
    "evaluate": "F, LGR_v(s), LGR(z) and coverage of a trained agent",
    "plot": "learning curves and skill trajectories (PNG)",
    "experts": "target states for LGR from a velocity-conditioned expert",
    "sweep": "a grid of train runs on Ray Tune (Table 5 and smaller)",
    "tune": "a hyperparameter search on Ray Tune: Optuna samples, ASHA stops early",
    "table": "the Table 5 layout from finished runs, the paper's values beside",
}

#: each command's module (``python -m sb3_vgcrl.<command>`` runs its ``main`` through a module of that name)
COMMAND_MODULES = {
    **{name: f"sb3_vgcrl.zoo.{name}" for name in ("train", "enjoy", "evaluate", "plot")},
    "experts": "sb3_vgcrl.experts",
    **{name: f"sb3_vgcrl.experiments.{name}" for name in ("sweep", "tune", "table")},
}


def add_run_flags(parser: argparse.ArgumentParser) -> None:
    """The flags that find a run (enjoy, evaluate, plot skills)."""
    parser.add_argument("--env", required=True, help="environment id")
    parser.add_argument("--algo", default=ALGO, help=f"rl_zoo3's flag: {ALGO} (the only algorithm here)")
    parser.add_argument("-f", "--folder", default="logs", help="log folder")
    parser.add_argument("--exp-id", type=int, default=0, help="run number (0: the latest)")
    parser.add_argument("--load-best", action="store_true", help="load best_model.zip")
    parser.add_argument("--load-checkpoint", type=int, default=None, help="load rl_model_<N>_steps.zip")
    parser.add_argument("--load-last-checkpoint", action="store_true", help="load the run's newest checkpoint (rl_zoo3's flag)")
    parser.add_argument("--gym-packages", nargs="+", default=[], help="modules to import to register more envs")
    parser.add_argument("--device", default="cpu")


def check_run_flags(args: argparse.Namespace) -> None:
    """The numbers of :func:`add_run_flags`, before a run is looked for.

    :raises ValueError: naming the flag, the value and what is allowed."""
    check_int_flags(args, {"exp_id": 0, "load_checkpoint": 1})
    if args.algo != ALGO:
        raise UserError(f"--algo: this package's runs are {ALGO}, got {args.algo!r}; other algorithms are rl_zoo3's")


def load_run_from_flags(args: argparse.Namespace) -> TrainedRun:
    """The :class:`~sb3_vgcrl.zoo.runs.TrainedRun` that :func:`add_run_flags`' flags name."""
    import_gym_packages(args.gym_packages)
    checkpoint = args.load_checkpoint
    if args.load_last_checkpoint:
        if checkpoint is not None or args.load_best:
            raise UserError("--load-last-checkpoint: give one of --load-best, --load-checkpoint, --load-last-checkpoint")
        steps = [checkpoint_step(p) for p in run_folder(args.folder, args.env, args.exp_id).glob("rl_model_*_steps.zip")]
        if not any(s is not None for s in steps):
            raise UserError(f"--load-last-checkpoint: the run of {args.env} has no checkpoint (rl_model_<N>_steps.zip)")
        checkpoint = max(s for s in steps if s is not None)
    return load_run(args.folder, args.env, args.exp_id, args.load_best, checkpoint, args.device)


class Interrupted(BaseException):
    """A stop signal (SIGINT, SIGTERM) arrived before there was anything to save."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def raise_interrupted(signum: int, frame: Any) -> None:
    """A signal handler: stop where we are (nothing to save yet)."""
    raise Interrupted(signum)


def one_line_warning(message: Any, category: type, filename: str, lineno: int, line: Optional[str] = None) -> str:
    """A warning as the commands print it: its category and message on one line (no source line)."""
    return f"{category.__name__}: {message}\n"


def exit_on_user_error(run: Callable[[Optional[List[str]]], int], argv: Optional[List[str]] = None) -> int:
    """``run(argv)``, warnings printed on one line each; a user error (any ``ValueError``: :class:`~sb3_vgcrl.checks.UserError` and the
    checks' errors) is printed as one line and gives exit code 2; a stop signal that ``run`` did not
    handle itself gives 128 + its number (130 for SIGINT, 143 for SIGTERM), as a shell reports it."""
    warnings.formatwarning = one_line_warning
    quiet_upstream_warnings()
    try:
        return run(argv)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted) as stop:
        signum = stop.signum if isinstance(stop, Interrupted) else signal.SIGINT
        print(f"{signal.Signals(signum).name}: stopped", file=sys.stderr)
        return 128 + int(signum)


def main(argv: Optional[List[str]] = None) -> int:
    """``sb3-vgcrl <command> ...``: the command's own ``main`` with the rest of the arguments."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        parser = argparse.ArgumentParser(prog="sb3-vgcrl", description=CONSOLE_HELP,
                                         formatter_class=argparse.RawDescriptionHelpFormatter,
                                         epilog="sb3-vgcrl <command> -h: the command's own flags and examples")
        sub = parser.add_subparsers(dest="command", required=True, metavar="command")
        for name, text in COMMANDS.items():
            sub.add_parser(name, help=text, add_help=False)
        parser.parse_args(argv[:1])  # prints usage and exits 2 for a missing or unknown command
        return 2
    return importlib.import_module(COMMAND_MODULES[argv[0]]).main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
