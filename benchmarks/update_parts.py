"""Milliseconds per SAC gradient step of VGCRL-SAC, part by part: SB3's update against ours.

One VGCRLSAC model (throughput.py's settings), warmed up with random actions, then gradient steps
in alternating chunks of two updates on the same model and buffer:

- ``sb3``: SB3's ``SAC.train`` body (2.9.2, copied below with timing marks; q's steps ride on the
  batch as in VGCRLSAC), with SB3's own (loop) Adam for the actor, critics and entropy coefficient;
- ``lean``: ``VGCRLSAC.train`` as shipped (LeanSAC's update), timed by wrapping its methods.

Times are exclusive (a part nested in another is not counted twice) and CPU-only, so no device
sync is needed between marks.

    python benchmarks/update_parts.py --spectral-norm 2.0 --repeats 5 --out benchmarks/results/update_parts_sn-2.0.json
"""

import argparse
import collections
import contextlib
import json
import pathlib
import sys
import time
import warnings
from typing import Callable, Dict, Iterator, List

import numpy as np
import torch as th
import torch.nn.functional as F

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402
from stable_baselines3.common.utils import polyak_update  # noqa: E402
from throughput import add_model_arguments, build  # noqa: E402

from sb3_vgcrl import VGCRLSAC, lean_sac  # noqa: E402

PARTS = ("sample", "relabel + rewards", "q step", "actor forward", "entropy coef", "critic", "actor", "target update")


class PartTimer:
    """Exclusive wall time per named part, in seconds: time inside a nested part counts for it only."""

    def __init__(self) -> None:
        self.totals: Dict[str, float] = collections.defaultdict(float)
        self._stack: List[List[float]] = []  # [start, time spent in children]

    @contextlib.contextmanager
    def part(self, name: str) -> Iterator[None]:
        frame = [time.perf_counter(), 0.0]
        self._stack.append(frame)
        try:
            yield
        finally:
            self._stack.pop()
            elapsed = time.perf_counter() - frame[0]
            self.totals[name] += elapsed - frame[1]
            if self._stack:
                self._stack[-1][1] += elapsed

    def wrap(self, obj: object, method: str, name: str) -> Callable[[], None]:
        """Time every call of ``obj.method`` (an instance's method or a module's function) as ``name``;
        returns the function that undoes it."""
        original, own = getattr(obj, method), method in vars(obj)

        def timed(*args, **kwargs):
            with self.part(name):
                return original(*args, **kwargs)

        object.__setattr__(obj, method, timed)
        if own:
            return lambda: object.__setattr__(obj, method, original)
        return lambda: object.__delattr__(obj, method)


def loop_adam(optimizer: th.optim.Optimizer) -> th.optim.Optimizer:
    """SB3's optimizer as SB3 builds it (Adam's per-tensor loop), on the same parameters."""
    return type(optimizer)([{**group, "fused": None, "foreach": None} for group in optimizer.param_groups],
                           **{**optimizer.defaults, "fused": None, "foreach": None})


def sb3_train(model: VGCRLSAC, optimizers: Dict[str, th.optim.Optimizer], timer: PartTimer, batch_size: int) -> None:
    """One gradient step of SB3 2.9.2's SAC.train (its body with marks), q's steps riding on the batch.

    :param optimizers: ``actor``, ``critic`` and ``ent_coef`` optimizers as SB3 builds them.
    """
    actor_optimizer, critic_optimizer, ent_coef_optimizer = optimizers["actor"], optimizers["critic"], optimizers["ent_coef"]
    model.policy.set_training_mode(True)
    model._update_learning_rate([actor_optimizer, critic_optimizer, ent_coef_optimizer])
    with model.posterior_trainer.sac_batch():
        replay_data = model.replay_buffer.sample(batch_size, env=model._vec_normalize_env)
        model.posterior_trainer.train_on(replay_data)
    discounts = replay_data.discounts if replay_data.discounts is not None else model.gamma
    actions_pi, log_prob = model.actor.action_log_prob(replay_data.observations)
    log_prob = log_prob.reshape(-1, 1)
    with timer.part("entropy coef"):
        ent_coef = th.exp(model.log_ent_coef.detach())
        ent_coef_loss = -(model.log_ent_coef * (log_prob + model.target_entropy).detach()).mean()
        ent_coef_loss.item()
        ent_coef.item()
        ent_coef_optimizer.zero_grad()
        ent_coef_loss.backward()
        ent_coef_optimizer.step()
    with timer.part("critic"):
        with th.no_grad():
            next_actions, next_log_prob = model.actor.action_log_prob(replay_data.next_observations)
            next_q_values = th.cat(model.critic_target(replay_data.next_observations, next_actions), dim=1)
            next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
            next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
            target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values
        current_q_values = model.critic(replay_data.observations, replay_data.actions)
        critic_loss = 0.5 * sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
        critic_loss.item()
        critic_optimizer.zero_grad()
        critic_loss.backward()
        critic_optimizer.step()
    with timer.part("actor"):
        q_values_pi = th.cat(model.critic(replay_data.observations, actions_pi), dim=1)
        min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
        actor_loss.item()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
    with timer.part("target update"):
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
        polyak_update(model.batch_norm_stats, model.batch_norm_stats_target, 1.0)


def instrument(model: VGCRLSAC, timer: PartTimer) -> None:
    buffer = model.replay_buffer
    timer.wrap(buffer, "sample", "sample")
    timer.wrap(buffer, "_latents_and_rewards", "relabel + rewards")
    timer.wrap(model.posterior_trainer, "train_on", "q step")
    timer.wrap(model.actor, "action_log_prob", "actor forward")  # SB3's column
    timer.wrap(lean_sac, "action_log_prob", "actor forward")  # LeanSAC's
    timer.wrap(model, "_entropy_step", "entropy coef")
    timer.wrap(model, "_critic_step", "critic")
    timer.wrap(model, "_actor_step", "actor")
    timer.wrap(model, "_update_targets", "target update")


def measure(args: argparse.Namespace, seed: int) -> Dict[str, Dict[str, float]]:
    """ms per gradient step per part, and in all, for each update."""
    model = build("vgcrl_sac", args, seed)
    model.learn(args.warmup)
    timer = PartTimer()
    instrument(model, timer)
    sb3_optimizers = {"actor": loop_adam(model.actor.optimizer), "critic": loop_adam(model.critic.optimizer),
                      "ent_coef": loop_adam(model.ent_coef_optimizer)}
    totals: Dict[str, Dict[str, float]] = {"sb3": collections.defaultdict(float), "lean": collections.defaultdict(float)}
    whole = {"sb3": 0.0, "lean": 0.0}
    for _ in range(args.steps // args.chunk):
        for kind in totals:
            timer.totals = totals[kind]
            start = time.perf_counter()
            for _ in range(args.chunk):
                if kind == "sb3":
                    sb3_train(model, sb3_optimizers, timer, args.batch_size)
                else:
                    model.train(1, args.batch_size)
            whole[kind] += time.perf_counter() - start
    steps = args.chunk * (args.steps // args.chunk)
    result = {}
    for kind in totals:
        parts = {name: 1e3 * totals[kind].get(name, 0.0) / steps for name in PARTS}
        parts["other"] = 1e3 * whole[kind] / steps - sum(parts.values())
        parts["total"] = 1e3 * whole[kind] / steps
        result[kind] = parts
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_arguments(parser)
    parser.add_argument("--steps", type=int, default=600, help="timed gradient steps per update and repeat")
    parser.add_argument("--chunk", type=int, default=50, help="gradient steps per turn when the two updates alternate")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")

    runs = []
    for repeat in range(args.repeats):
        result = measure(args, seed=repeat)
        runs.append(result)
        for kind, parts in result.items():
            print(f"repeat {repeat} {kind:5s}: " + ", ".join(f"{k} {v:.3f}" for k, v in parts.items()), flush=True)
    medians = {kind: {part: float(np.median([r[kind][part] for r in runs])) for part in runs[0][kind]} for kind in runs[0]}
    print("median ms per gradient step:")
    for part in medians["sb3"]:
        print(f"  {part:18s} sb3 {medians['sb3'][part]:7.3f}   lean {medians['lean'][part]:7.3f}")
    if args.out is not None:
        out = {**run_metadata(), "settings": {k: v for k, v in vars(args).items() if k != "out"},
               "ms_per_gradient_step": runs, "median": medians}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(out, indent=2, default=str) + "\n")
        tmp.replace(args.out)


if __name__ == "__main__":
    main()
