"""Expert target states for latent goal reaching (the paper's appendix D.2).
"""

import argparse
import json
import pathlib
import sys
import time
from typing import Any, Dict, List, Optional, Union

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.envs.layouts import VELOCITY_LAYOUTS, velocity_layout
from sb3_vgcrl.envs.rotation import has_free_root
from sb3_vgcrl.experts.collection import collect_target_states, model_obs_dim, probe_expert, reference_rollouts
from sb3_vgcrl.experts.training import (
    ALIVE_BONUS_RULES,
    REFILL_STEPS,
    STATES_PER_TARGET,
    ExpertStopped,
    recorded_task,
    speeds_along_x,
    target_velocities,
    train_expert,
)
from sb3_vgcrl.target_states import TargetStates, save_target_states

#: the rest of ``--help`` below the module docstring
USAGE = """A single SAC expert conditioned on the target velocity (the target is appended to its
observation) is trained across all targets, instead of 49 separate experts (the paper's
route, too costly on 2 CPU cores). Its rollouts give 6 states per target velocity, saved
to a versioned ``.npz`` with the target of each state, the observation layout, the budget
and how well the expert tracked each target::

    python -m sb3_vgcrl.experts train   --env HalfCheetah-v4 -n 50000 -o experts/HalfCheetah-v4.zip
    python -m sb3_vgcrl.experts collect --env HalfCheetah-v4 --model experts/HalfCheetah-v4.zip \
        -o sb3_vgcrl/data/target_states_HalfCheetah-v4.npz
    python -m sb3_vgcrl.experts probe --env Ant-v4 --checkpoints benchmarks/results/experts/checkpoints/Ant-v4 --rotate

Nothing on the training path imports :mod:`sb3_vgcrl.experts`: runs read the sets through
:mod:`sb3_vgcrl.target_states` (``load_target_states("HalfCheetah-v4")`` loads a set shipped in the package).
"""


def checkpoint_budget(model_path: pathlib.Path) -> Dict[str, Any]:
    """What ``experts train``'s sidecar would say of a checkpoint, read from the ``progress.json`` beside it when
    that names this checkpoint (its steps, seconds and task; whether it rotates is not recorded there, but a
    ``speed_only`` expert always does); else ``{}``."""
    progress_file = model_path.parent / "progress.json"
    if not progress_file.is_file():
        return {}
    progress = json.loads(progress_file.read_text())
    if progress.get("checkpoint") != model_path.name:
        return {}
    task = recorded_task(progress)
    return {"n_timesteps": progress["num_timesteps"], "seconds": progress["seconds"], "checkpoint": model_path.name,
            "train_env_kwargs": task["env_kwargs"], "max_tilt": task["max_tilt"], "penalty_beta": task["penalty_beta"],
            "ctrl_cost_weight": task["ctrl_cost_weight"], "speed_only": task["speed_only"],
            "alive_bonus": task.get("alive_bonus"), "refill_steps": progress.get("refill_steps", 0)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.experts", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    train_p = sub.add_parser("train", help="train a velocity-conditioned expert with SB3 SAC")
    collect_p = sub.add_parser("collect", help="roll an expert out and save the target states")
    probe_p = sub.add_parser("probe", help="one episode per training speed of an expert's newest checkpoint: "
                                           "how long it stays up and how well it tracks")
    for p in (train_p, collect_p, probe_p):
        p.add_argument("--env", required=True, choices=sorted(VELOCITY_LAYOUTS))
        p.add_argument("--seed", type=int, default=0)
    probe_p.add_argument("--checkpoints", type=pathlib.Path, required=True, help="an expert's checkpoint folder")
    probe_p.add_argument("--rotate", action="store_true", help="the expert trains with --rotate (its speeds along +x)")
    probe_p.add_argument("--max-speed", type=float, default=None, help="with --rotate: its --max-speed")
    probe_p.add_argument("--episode-steps", type=int, default=1000)
    train_p.add_argument("-n", "--n-timesteps", type=int, default=100_000)
    train_p.add_argument("-o", "--out", type=pathlib.Path, required=True, help="expert .zip")
    train_p.add_argument("--learning-starts", type=int, default=10_000)
    train_p.add_argument("--save-freq", type=int, default=10_000, help="checkpoint every N steps (the same command continues)")
    train_p.add_argument("--refill-steps", type=int, default=REFILL_STEPS,
                         help="continuing a checkpoint without its replay buffer: steps of its policy that refill it first")
    train_p.add_argument("--checkpoints", type=pathlib.Path, default=None,
                         help="checkpoint folder (default: next to --out, <out>_checkpoints)")
    train_p.add_argument("--rotate", action="store_true",
                         help="x-y robots: train on the grid's speeds along +x only; collect rotates the states "
                              "about the vertical axis to each target's direction")
    train_p.add_argument("--max-speed", type=float, default=None, help="with --rotate: train on speeds up to this (m/s)")
    train_p.add_argument("--no-termination", action="store_true",
                         help="train without the env's termination on falling (terminate_when_unhealthy=False: "
                              "a fall is no way out, and trying to move no risk); collect rolls out in the same env")
    train_p.add_argument("--max-tilt", type=float, default=None,
                         help="free-root robots: also end an episode when the torso tilts more than this many degrees "
                              "from the vertical (90: on its side or back, where an Ant cannot get up)")
    train_p.add_argument("--alive-bonus", default="1", help="reward per step alive, or 'auto': 1 + the largest Huber "
                         "penalty of standing still, so that falling never pays, or 'per-target': 1 + that penalty "
                         "on the episode's own target, so that standing still earns exactly 1 on every target")
    train_p.add_argument("--penalty-beta", type=float, default=1.0,
                         help="m/s where the tracking penalty turns from quadratic to linear (small: about |v* - v|)")
    train_p.add_argument("--speed-only", action="store_true",
                         help="with --rotate: track the speed in any direction (collect turns each state by its own "
                              "velocity's direction onto its target's)")
    train_p.add_argument("--ctrl-cost", default="0", help="weight w of a control cost w sum(action^2) in the reward, "
                         "or 'env': the env's own weight (Ant-v4 0.5)")
    collect_p.add_argument("--model", type=pathlib.Path, required=True, help="expert .zip from 'train'")
    collect_p.add_argument("-o", "--out", type=pathlib.Path, required=True, help="target-state .npz")
    collect_p.add_argument("--states-per-target", type=int, default=STATES_PER_TARGET)
    collect_p.add_argument("--episode-steps", type=int, default=1000)
    collect_p.add_argument("--tolerance", type=float, default=None,
                           help="m/s a kept state's own velocity may be off its target (default 0.15 for x, 0.3 for x-y)")
    collect_p.add_argument("--episodes-per-target", type=int, default=5)
    collect_p.add_argument("--rotate", action="store_true",
                           help="the expert was trained with --rotate (read from its .json sidecar when there is one; "
                                "a checkpoint's task is read from the progress.json beside it)")
    collect_p.add_argument("--max-expert-ratio", type=float, default=1.0,
                           help="write no set on whose targets the expert's LGR_v(s) is not below this share of a "
                                "zero-action policy's (1: the expert must beat standing still)")
    collect_p.add_argument("--min-targets", type=int, default=2,
                           help="write no set that keeps fewer targets (one target at rest scores a motionless agent perfect)")
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    if args.command == "train":
        n_axes = len(velocity_layout(args.env).info_keys)
        if args.rotate and n_axes != 2:
            parser.error(f"--rotate: {args.env} has {n_axes} velocity axis; rotation needs the two of x-y")
        if args.max_speed is not None and not args.rotate:
            parser.error("--max-speed: only with --rotate")
        if args.speed_only and not args.rotate:
            parser.error("--speed-only: only with --rotate (its states are turned onto their targets)")
        try:
            alive_bonus: Union[float, str] = args.alive_bonus if args.alive_bonus in ALIVE_BONUS_RULES else float(args.alive_bonus)
        except ValueError:
            parser.error(f"--alive-bonus: {args.alive_bonus!r} is neither a number nor one of {', '.join(ALIVE_BONUS_RULES)}")
        if not args.penalty_beta > 0:
            parser.error(f"--penalty-beta: {args.penalty_beta:g}; allowed: a positive speed (m/s)")
        ctrl_cost: Union[float, str] = args.ctrl_cost
        if ctrl_cost != "env":
            try:
                ctrl_cost = float(args.ctrl_cost)
            except ValueError:
                ctrl_cost = float("nan")  # refused below
            if not ctrl_cost >= 0:
                parser.error(f"--ctrl-cost: {args.ctrl_cost!r}; allowed: a weight >= 0 or 'env'")
        if args.max_tilt is not None and not 0 < args.max_tilt <= 180:
            parser.error(f"--max-tilt: {args.max_tilt:g} degrees; allowed: more than 0, at most 180")
        targets = speeds_along_x(args.max_speed) if args.rotate else None
        env_kwargs = {"terminate_when_unhealthy": False} if args.no_termination else {}
        robot = gym.make(args.env)  # what the flags below ask of the env, checked before any long work
        if ctrl_cost == "env" and not hasattr(robot.unwrapped, "_ctrl_cost_weight"):
            parser.error(f"--ctrl-cost env: {args.env} has no control cost weight of its own")
        if env_kwargs and not hasattr(robot.unwrapped, "_terminate_when_unhealthy"):
            parser.error(f"--no-termination: {args.env} has no termination on falling to turn off")
        if args.max_tilt is not None and not has_free_root(robot):
            parser.error(f"--max-tilt: {args.env}'s robot has no free root joint whose tilt it could read")
        robot.close()
        try:
            model, seconds = train_expert(args.env, args.n_timesteps, args.out, seed=args.seed, verbose=1,
                                          save_freq=args.save_freq, targets=targets, alive_bonus=alive_bonus,
                                          checkpoints=args.checkpoints, env_kwargs=env_kwargs, max_tilt=args.max_tilt,
                                          penalty_beta=args.penalty_beta, ctrl_cost=ctrl_cost, speed_only=args.speed_only,
                                          refill_steps=args.refill_steps,
                                          learning_starts=args.learning_starts)
        except ExpertStopped as stopped:
            print(f"{stopped}; checkpoint {stopped.checkpoint or 'none yet'}; the same command continues from it",
                  file=sys.stderr)
            return 128 + int(stopped.signum)
        task = model.get_env()  # what it trained on, for the record
        assert task is not None
        meta = {"env_id": args.env, "n_timesteps": int(model.num_timesteps), "seconds": round(seconds, 1), "seed": args.seed,
                "learning_starts": args.learning_starts, "algorithm": "LeanSAC (SB3 SAC's update), SB3 defaults",
                "expert_obs_dim": model_obs_dim(args.env, model), "rotate": bool(args.rotate),
                "train_env_kwargs": env_kwargs, "max_tilt": args.max_tilt, "penalty_beta": args.penalty_beta,
                "ctrl_cost_weight": task.get_attr("ctrl_cost_weight")[0], "speed_only": bool(args.speed_only),
                "train_targets": task.get_attr("targets")[0].tolist(), "alive_bonus": task.get_attr("alive_bonus")[0]}
        with atomic_open(args.out.with_suffix(".json"), "w") as file:
            file.write(json.dumps(meta, indent=2) + "\n")
        print(f"expert: {args.out} ({args.n_timesteps} steps, {seconds:.0f} s)")
        return 0
    if args.command == "probe":
        progress_file = args.checkpoints / "progress.json"
        if not progress_file.is_file():
            print(f"error: --checkpoints: no progress.json in {args.checkpoints}", file=sys.stderr)
            return 2
        progress = json.loads(progress_file.read_text())
        recorded = recorded_task(progress)
        model = SAC.load(args.checkpoints / progress["checkpoint"], device="cpu")
        targets = speeds_along_x(args.max_speed) if args.rotate else target_velocities(len(velocity_layout(args.env).info_keys))
        print(f"{progress['checkpoint']} ({progress['num_timesteps']} steps, {progress['seconds']:.0f} s), "
              f"env kwargs {recorded['env_kwargs']}, max tilt {recorded['max_tilt']}:")
        for row in probe_expert(args.env, model, targets, args.episode_steps, args.seed, recorded["env_kwargs"], recorded["max_tilt"],
                                recorded["speed_only"]):
            print(f"  v* {','.join(f'{v:.2f}' for v in row['target'])}: {row['steps']} steps"
                  f"{' (fell)' if row['fell'] else ''}, mean |v - v*| {row['mean_velocity_error']} m/s, "
                  f"{100 * row['within_tolerance']:.0f} % of the second half within tolerance")
        return 0
    if not args.model.is_file():
        print(f"error: --model: no file {args.model}", file=sys.stderr)
        return 2
    model = SAC.load(args.model, device="cpu")
    sidecar = args.model.with_suffix(".json")
    budget = json.loads(sidecar.read_text()) if sidecar.is_file() else checkpoint_budget(args.model)
    rotate = bool(args.rotate or budget.get("rotate", False) or budget.get("speed_only", False))
    started = time.time()
    rollout_env: Dict[str, Any] = {"env_kwargs": budget.get("train_env_kwargs") or {}, "max_tilt": budget.get("max_tilt"),
                                   "speed_only": bool(budget.get("speed_only", False))}
    data, report = collect_target_states(args.env, model, args.states_per_target, args.episode_steps, args.seed,
                                         args.tolerance, args.episodes_per_target, rotate=rotate, **rollout_env)
    if report["targets_kept"] < args.min_targets:
        print(f"error: {report['targets_kept']} target(s) of {args.env} have {args.states_per_target} states within "
              f"{report['tolerance']} m/s, fewer than --min-targets {args.min_targets}: nothing written", file=sys.stderr)
        return 1
    kept = np.unique(data["target_velocity"], axis=0)
    data.update(reference_rollouts(args.env, model, kept, args.episode_steps, args.seed, rotate=rotate, **rollout_env))
    metadata = {
        "expert": "one SAC policy conditioned on the target velocity, trained across all targets" if not rotate else
                  "one SAC policy conditioned on the target speed along +x (the grid's 2-D speeds); its steady-gait "
                  "states turned about the vertical axis to each target's direction (sb3_vgcrl.envs.rotation)"
                  if not rollout_env["speed_only"] else
                  "one SAC policy conditioned on the target speed, in any direction (the grid's 2-D speeds); each "
                  "steady-gait state at its target's speed turned about the vertical axis so that its own velocity "
                  "points in its target's direction (sb3_vgcrl.envs.rotation)",
        "expert_train_targets": budget.get("train_targets"), "expert_alive_bonus": budget.get("alive_bonus"),
        "expert_penalty_beta": budget.get("penalty_beta"), "expert_speed_only": budget.get("speed_only", False),
        "expert_train_env_kwargs": budget.get("train_env_kwargs"), "expert_max_tilt": budget.get("max_tilt"),
        "expert_env_id": budget.get("env_id"), "expert_obs_dim": budget.get("expert_obs_dim"),
        "expert_budget_timesteps": budget.get("n_timesteps"), "expert_train_seconds": budget.get("seconds"),
        "expert_checkpoint": budget.get("checkpoint"),
        "states_per_target": args.states_per_target, "episode_steps": args.episode_steps, "seed": args.seed,
        "collection": report, "collect_seconds": None, "velocity_obs_indices": list(velocity_layout(args.env).obs_indices),
        "tracking_error_per_target": {",".join(f"{v:g}" for v in t): e.tolist() for t, e in zip(kept, data["tracking_error"])},
    }
    states = TargetStates(data["observations"], data["target_velocity"], data["positions"], data["tracking_error"],
                          metadata, {k: v for k, v in data.items() if k.startswith("reference_")})
    metadata["reference_scores"] = {k: v for k, v in states.reference_scores().items() if v is not None}
    refs = metadata["reference_scores"]
    if not refs["LGR_v_expert"] < args.max_expert_ratio * refs["LGR_v_zero"]:
        print(f"error: on the {len(kept)} kept targets of {args.env} the expert's LGR_v(s) {refs['LGR_v_expert']:.3f} is not below "
              f"{args.max_expert_ratio:g} x a zero-action policy's {refs['LGR_v_zero']:.3f} (--max-expert-ratio): "
              "these states would not tell reaching from standing still; nothing written", file=sys.stderr)
        return 1
    metadata["reference_episode_steps"] = args.episode_steps
    metadata["collect_seconds"] = round(time.time() - started, 1)
    save_target_states(args.out, args.env, data, metadata)
    print(f"{len(data['observations'])} target states ({report['targets_kept']}/{report['targets_total']} targets within "
          f"{report['tolerance']} m/s) -> {args.out}; LGR_v(s) of a zero-action policy {refs['LGR_v_zero']:.3f}, "
          f"of the expert {refs['LGR_v_expert']:.3f}; dropped: {report['dropped_targets'] or 'none'}")
    return 0

