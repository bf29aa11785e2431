"""Redo the LGR columns of a trial's evaluations on another target-state set, from its checkpoints.

    python benchmarks/reevaluate_lgr.py benchmarks/results/seeds_200k/evaluations_HalfCheetah-v4_G2_fixed+pher_s0.npz \
        --models benchmarks/runs/seeds_200k/HalfCheetah-v4_G2_fixed+pher_s0 --target-states HalfCheetah-v4 -o OUT.npz

For every evaluation of ``EVALUATIONS`` (a run's ``evaluations.npz`` or a published ``evaluations_<trial>.npz``)
it loads the checkpoint of that step (``rl_model_<step>_steps.zip`` in the run below ``--models``; for the last
evaluation the final model too), and recomputes LGR_v(s), LGR(z) and the set's zero-action and expert scores
with :func:`sb3_vgcrl.zoo.run_metrics.lgr_metrics`, called exactly as the run's own evaluations called it (the run's
seed, ``--eval-episodes`` and ``--eval-lgr-targets`` from its ``args.yml``). F and its episodes are kept: they
do not depend on the target states. An evaluation without a checkpoint keeps NaN in the LGR columns, so no
number from the old set stays under the new set's name. The final model is not quite the last evaluation's:
SB3 runs one more ``train()`` after the last step's callbacks. ``--check`` recomputes on the run's *old* set and
asserts that LGR_v and LGR(z) equal the recorded (checkpoints only): that the evaluations were reproduced.
Writes ``OUT.npz`` atomically, with ``LGR_target_states`` (the set's name or path) and ``LGR_reevaluated``
(per evaluation: 1 from its checkpoint, 2 from the final model, 0 when left NaN).
"""

import argparse
import pathlib
import sys
import time

import numpy as np

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.target_states import REFERENCE_KEYS, target_states_for
from sb3_vgcrl.zoo.run_metrics import lgr_metrics
from sb3_vgcrl.zoo.runs import RunNotFound, load_run

#: what a target-state set changes: LGR and the set's reference scores (the keys lgr_metrics returns)
LGR_KEYS = ("LGR_v", "LGR_z", *REFERENCE_KEYS)


def checkpoint_run(models: str, env_id: str, step: int, last: bool):
    """The run's model at ``step``: its checkpoint, else (for the last evaluation) its final model; else None."""
    try:
        return load_run(models, env_id, load_checkpoint=step)
    except RunNotFound:
        pass
    if last:
        run = load_run(models, env_id)
        if run.model.num_timesteps == step:
            return run
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("evaluations", help="the run's evaluations.npz or a published evaluations_<trial>.npz")
    parser.add_argument("--models", required=True, help="the trial's log folder (as train's -f): its checkpoints")
    parser.add_argument("--env", default=None, help="env id (default: read from the file name)")
    parser.add_argument("--target-states", required=True, help="the set to evaluate on: a name or a .npz path")
    parser.add_argument("--check", action="store_true", help="the set is the run's own: assert LGR_v and LGR(z) are reproduced")
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args()
    env_id = args.env or pathlib.Path(args.evaluations).stem.removeprefix("evaluations_").split("_G")[0]
    recorded = dict(np.load(args.evaluations))
    target_states = target_states_for(env_id, args.target_states)
    data = {**recorded, **{key: np.full(len(recorded["timesteps"]), np.nan) for key in LGR_KEYS}}
    done = np.zeros(len(recorded["timesteps"]), dtype=np.int8)
    for i, step in enumerate(recorded["timesteps"].tolist()):
        run = checkpoint_run(args.models, env_id, step, last=i == len(done) - 1)
        if run is None:
            print(f"{step}: no checkpoint, LGR left NaN", flush=True)
            continue
        flags = run.recorded_flags()
        normalizer = run.observation_normalizer()
        start = time.time()
        metrics = lgr_metrics(run.model, env_id, run.config, target_states,
                              n_targets=flags.get("eval_lgr_targets"), seed=int(flags["seed"]),
                              normalize_obs=normalizer.normalize_obs if normalizer is not None else None)
        exact = run.model_path.name.startswith("rl_model_")
        for key in ("LGR_v", "LGR_z") if args.check and exact else ():
            if not np.isclose(metrics[key], recorded[key][i], rtol=1e-5):
                sys.exit(f"{step}: {key} {metrics[key]} against the recorded {recorded[key][i]}")
        for key in LGR_KEYS:
            data[key][i] = np.nan if metrics.get(key) is None else metrics[key]
        done[i] = 1 if exact else 2
        print(f"{step}: LGR_v {data['LGR_v'][i]:.3f} (zero {data['LGR_v_zero'][i]:.3f}, expert "
              f"{data['LGR_v_expert'][i]:.3f})  LGR_z {data['LGR_z'][i]:.3f}  from {run.model_path.name} "
              f"({time.time() - start:.0f} s)", flush=True)
    data.update(LGR_target_states=np.array(args.target_states), LGR_reevaluated=done)
    with atomic_open(args.output, "wb") as file:
        np.savez(file, **data)
    print(f"wrote {args.output}: {int((done > 0).sum())} of {len(done)} evaluations on {args.target_states} "
          f"({int((done == 2).sum())} from the final model)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
