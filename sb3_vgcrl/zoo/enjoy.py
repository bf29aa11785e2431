"""Run a trained VGCRL-SAC agent for chosen latents; print intrinsic returns; write a video.

    python -m sb3_vgcrl.enjoy --env WindyPointMass2D-v0 --z 0.5,-0.2
    python -m sb3_vgcrl.enjoy --env Ant-v4 --sweep 8 --video
    python -m sb3_vgcrl.enjoy --env HalfCheetah-v4 --skill 3 --load-best   (categorical prior)
"""

import argparse
import os
import pathlib
import sys
from typing import Any, Dict, List, Optional

import imageio.v2 as imageio
import numpy as np

from sb3_vgcrl.atomic import atomic_path
from sb3_vgcrl.checks import MAX_SEED, check_int_flags
from sb3_vgcrl.priors import sweep_latents
from sb3_vgcrl.zoo.cli import add_run_flags, check_run_flags, exit_on_user_error, load_run_from_flags

#: the rest of ``--help`` below the module docstring
USAGE = """    python -m sb3_vgcrl.enjoy --env PointMaze_Medium-v3 --goal 1.0,-1.0  (reach the x-y (1, -1))

Latents: ``--z`` (one latent, comma-separated), ``--skill K`` (one-hot class K),
``--sweep N`` (box prior: N latents on a circle of radius 0.8 in the first two dimensions,
evenly spaced on [-0.8, 0.8] when G = 1; categorical prior: every skill), ``--goal`` (goal features
g*, comma-separated, in the units q reads them: a maze's x-y, velocity entries, ...: the skill
z* = mode q(z | g*), and each episode's distance |g - g*| at its end), or, by default,
``--n-episodes`` latents drawn from the prior.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.enjoy", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_flags(parser)
    latents = parser.add_mutually_exclusive_group()
    latents.add_argument("--z", default=None, help="one latent, e.g. 0.5,-0.2")
    latents.add_argument("--skill", type=int, default=None, help="a skill index (categorical prior)")
    latents.add_argument("--sweep", type=int, default=None, help="a sweep of N latents (see above)")
    latents.add_argument("--goal", default=None, help="goal features to reach, e.g. 1.0,-1.0 (see above)")
    parser.add_argument("--n-episodes", type=int, default=3, help="episodes per latent (prior samples by default)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=None,
                        help="env steps in all (rl_zoo3's meaning): the episodes stop once this many have run")
    parser.add_argument("--no-render", action="store_true",
                        help="rl_zoo3's flag, taken as it is: this command never opens a window (--video writes an mp4)")
    parser.add_argument("--stochastic", action="store_true", help="sample actions (default: deterministic)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--video", nargs="?", const="auto", default=None,
                        help="write an mp4 (default path: <run>/videos/<Env>-<latents>.mp4)")
    return parser


def parse_vector(flag: str, text: str) -> np.ndarray:
    """``"0.5,-0.2"`` as a float32 vector.

    :raises ValueError: naming the flag."""
    try:
        return np.array([float(v) for v in text.split(",")], dtype=np.float32)
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated numbers, got {text!r}") from None


def goal_to_reach(args: argparse.Namespace, goal_dim: int) -> Optional[np.ndarray]:
    """``--goal`` as goal features ``(goal_dim,)``, or None without it."""
    if args.goal is None:
        return None
    goal = parse_vector("--goal", args.goal)
    if goal.shape != (goal_dim,) or not np.isfinite(goal).all():
        raise ValueError(f"--goal: the run's goal features have {goal_dim} finite values, got {args.goal!r}")
    return goal


def latents_to_run(args: argparse.Namespace, prior, rng: np.random.Generator) -> List[np.ndarray]:
    if args.z is not None:
        z = parse_vector("--z", args.z)
        if z.shape != (prior.dim,):
            raise ValueError(f"--z: the latent has {prior.dim} dimensions, got {len(z)} values")
        if prior.discrete:
            raise ValueError("--z: the prior is categorical; use --skill")
        if not prior.contains(z):
            raise ValueError(f"--z: {args.z} is outside the prior's support, {prior.support_text}")
        return [z] * args.n_episodes
    if args.skill is not None:
        if not prior.discrete:
            raise ValueError("--skill: the prior is a continuous box; use --z")
        if not 0 <= args.skill < prior.dim:
            raise ValueError(f"--skill: must be in [0, {prior.dim - 1}], got {args.skill}")
        return [np.eye(prior.dim, dtype=np.float32)[args.skill]] * args.n_episodes
    if args.sweep is not None:
        return sweep_latents(prior, args.sweep)
    return [prior.sample_numpy(rng) for _ in range(args.n_episodes)]


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(enjoy, argv)


def enjoy(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    check_run_flags(args)
    check_int_flags(args, {"n_episodes": 1, "skill": 0, "sweep": 1, "n_timesteps": 1, "seed": 0}, {"seed": MAX_SEED})
    if args.video is not None and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"  # offscreen MuJoCo rendering on a machine without a screen
    trained = load_run_from_flags(args)
    model, folder = trained.model, trained.folder
    goal = goal_to_reach(args, model.posterior.goal_dim)
    if goal is not None:
        latents = [model.latent_for(goal)] * args.n_episodes
        print(f"goal g* = {np.array2string(goal, precision=3, separator=',')}: "
              f"z* = mode q(z | g*) = {np.array2string(latents[0], precision=3, separator=',')}")
    else:
        latents = latents_to_run(args, model.prior, np.random.default_rng(args.seed))
    env = trained.make_env(**({"render_mode": "rgb_array"} if args.video else {}))
    env.step_reward = "step"  # every step's reward, so that an episode cut by -n is summed too
    env.attach_posterior(model.posterior)
    normalizer = trained.observation_normalizer(env)

    frames: list = []
    distance_head = f" {'|g - g*| at end':>16}" if goal is not None else ""
    print(f"{'episode':>7}  {'latent':<28} {'intrinsic return':>16} {'F (nats/step)':>14} {'env return':>11} "
          f"{'steps':>6}{distance_head}")
    total = 0
    for episode, latent in enumerate(latents):
        if args.n_timesteps is not None and total >= args.n_timesteps:
            break
        obs, _ = env.reset(seed=args.seed + episode, options={"latent": latent})
        intrinsic, steps, done = 0.0, 0, False
        info: Dict[str, Any] = {}
        while not done and (args.n_timesteps is None or total < args.n_timesteps):
            policy_obs = normalizer.normalize_obs(obs) if normalizer is not None else obs
            action, _ = model.predict(policy_obs, deterministic=not args.stochastic)
            obs, reward, terminated, truncated, info = env.step(action)
            intrinsic, steps, done = intrinsic + float(reward), steps + 1, terminated or truncated
            total += 1
            if args.video:
                frames.append(env.render())
        latent_text = np.array2string(latent, precision=2, separator=",", max_line_width=200)
        distance = f" {np.linalg.norm(obs['achieved_goal'] - goal):>16.3f}" if goal is not None else ""
        print(f"{episode:>7}  {latent_text:<28} {intrinsic:>16.3f} {intrinsic / max(steps, 1):>14.4f} "
              f"{info.get('env_return', float('nan')):>11.2f} {steps:>6}{distance}")
    if args.video:
        path = video_path(args, folder)
        write_video(path, frames, fps=env.metadata.get("render_fps", 30))
        print(f"video: {path}")
    env.close()
    return 0


def video_path(args: argparse.Namespace, folder: pathlib.Path) -> pathlib.Path:
    if args.video != "auto":
        return pathlib.Path(args.video)
    tag = f"z{args.z}" if args.z else f"goal{args.goal}" if args.goal else f"skill{args.skill}" if args.skill is not None else (
        f"sweep{args.sweep}" if args.sweep else "prior")
    return folder / "videos" / f"{args.env}-{tag}.mp4"


def write_video(path: pathlib.Path, frames: list, fps: int) -> None:
    with atomic_path(path) as tmp:
        imageio.mimwrite(tmp, frames, fps=fps, macro_block_size=1)


if __name__ == "__main__":
    sys.exit(main())
