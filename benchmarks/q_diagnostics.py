"""What a trained run's q makes of its own skills (issue 22: why Ant-v4 learns no skills within 200k steps while
HalfCheetah-v4 does). For each run folder, ``--latents`` latents spread over the prior
(``sb3_vgcrl.priors.spread_latents``) each get one deterministic episode of at most ``--steps`` steps in the run's
own env; over the goal features g of every step reached:

- ``q_std``: q's std per latent dimension, the geometric mean over states (Gaussian families; with the box prior
  it is the std of u = atanh z, clipped to [0.3, 10] by SPEC); null for a family without one;
- ``q_mean_spread``: the std over states of q's mean per dimension (u space with the box prior): how far q's
  belief moves between the states the skills reach;
- ``z_vs_mode_corr``: per dimension, Pearson's correlation over episodes between z and mode q(g_T) at the last
  step (1: the skills end where q says their latent is; 0: q cannot tell them apart);
- ``displacement``: the median over episodes of |p_T - p_0|, p the torso position in ``info`` (x-y for Ant and
  Humanoid, x for HalfCheetah; m);
- ``F``: the intrinsic objective over these steps (nats per step).

    python benchmarks/q_diagnostics.py benchmarks/results/seeds_200k/*/vgcrl_sac/* \\
        --out benchmarks/results/seeds_200k/q_diagnostics.json
"""

import argparse
import json
import pathlib
import sys
from typing import Any, Dict, List, Optional

import numpy as np
import torch as th

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402
from maze_coverage import load_run_folder  # noqa: E402

from sb3_vgcrl.atomic import atomic_open  # noqa: E402
from sb3_vgcrl.envs import layouts  # noqa: E402
from sb3_vgcrl.metrics import distances_from_start, intrinsic_objective, rollout  # noqa: E402
from sb3_vgcrl.priors import spread_latents  # noqa: E402


def _rounded(values: Optional[np.ndarray]) -> Optional[List[float]]:
    return None if values is None else [round(float(v), 4) for v in values]


def diagnose(folder: pathlib.Path, n_latents: int, steps: int, seed: int) -> Dict[str, Any]:
    trained = load_run_folder(folder)
    q, prior = trained.model.posterior, trained.model.prior
    latents = spread_latents(prior, n_latents, seed)
    reached = rollout(trained.policy(), trained.make_env, latents, seed=seed, max_steps=steps,
                      position_keys=layouts.position_keys(trained.env_id))
    goals = th.as_tensor(np.concatenate(reached.goals), dtype=th.float32, device=q.device)
    last = th.as_tensor(np.stack([g[-1] for g in reached.goals]), dtype=th.float32, device=q.device)
    with th.no_grad():
        params = q.params(goals)
        modes = q.mode(last).cpu().numpy()
    log_std = params.get("log_std")
    moved = distances_from_start(reached)
    z_dims = latents.shape[1] if latents.ndim == 2 and modes.shape == latents.shape else 0
    return {
        "run": str(folder), "env": trained.env_id, "num_timesteps": int(trained.model.num_timesteps),
        "episodes": len(latents), "steps": int(goals.shape[0]),
        "q_std": _rounded(None if log_std is None else log_std.mean(0).exp().cpu().numpy().reshape(-1)),
        "q_mean_spread": _rounded(params["mean"].std(0).cpu().numpy().reshape(-1)),
        "z_vs_mode_corr": _rounded(np.array([np.corrcoef(latents[:, i], modes[:, i])[0, 1] for i in range(z_dims)])),
        "displacement": round(float(np.median(moved)), 3) if moved.size else None,
        "F": round(intrinsic_objective(reached, q, prior), 4),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="run folders (<...>/vgcrl_sac/<Env>_<N>)")
    parser.add_argument("--latents", type=int, default=16)
    parser.add_argument("--steps", type=int, default=1000, help="at most this many steps per episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, required=True)
    args = parser.parse_args()
    rows = []
    for folder in args.runs:
        rows.append(diagnose(folder, args.latents, args.steps, args.seed))
        print(json.dumps(rows[-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(args.out, "w") as file:
        file.write(json.dumps({"meta": run_metadata(), "settings": {k: str(v) for k, v in vars(args).items()},
                               "results": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
