"""IntrinsicEvalCallback: one rollout per evaluation episode, F and coverage from those episodes, every
``eval/*`` value in SB3's own dump of that evaluation (no patched ``logger.dump``)."""

import csv

import numpy as np
import pytest
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_vgcrl import VGCRLSAC, IntrinsicEvalCallback
from sb3_vgcrl.metrics import coverage, intrinsic_objective, intrinsic_objective_of
from tests.helpers import TINY_SAC, cheetah


@pytest.mark.parametrize("n_eval_envs", [1, 2])
def test_an_evaluation_rolls_each_episode_out_once_and_scores_it(tmp_path, n_eval_envs):
    seen = []

    def extra(model, episodes):
        seen.append((episodes, intrinsic_objective(episodes, model.posterior, model.prior)))
        return {"coverage": coverage(episodes), "LGR_z": None}

    eval_env = DummyVecEnv([lambda: Monitor(cheetah(episode_steps=30)) for _ in range(n_eval_envs)])
    callback = IntrinsicEvalCallback(eval_env, n_eval_episodes=3, eval_freq=60, log_path=str(tmp_path),
                                     extra_metrics=extra, eval_seed=7, position_keys=("x_position",))
    model = VGCRLSAC("MultiInputPolicy", cheetah(episode_steps=30), seed=0, device="cpu", **TINY_SAC)
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    model.learn(120, callback=callback)

    assert len(seen) == 2 and callback.episodes is None
    for (episodes, f_of_states), results, lengths in zip(seen, callback.evaluations_results, callback.evaluations_length):
        assert len(episodes.goals) == 3 and [len(g) for g in episodes.goals] == list(lengths) == [30, 30, 30]
        # the F, the coverage and SB3's returns are of the same three episodes
        f, f_sem = intrinsic_objective_of(results, lengths)
        assert f_of_states == pytest.approx(f, rel=1e-5), "q's rewards of the recorded states are the episodes' returns"
        cells = {int(np.floor(x)) for p in episodes.positions for x in p[:, 0]}
        assert coverage(episodes) == len(cells) >= 1
    stored = np.load(tmp_path / "evaluations.npz")
    np.testing.assert_allclose(stored["F"], stored["results"].sum(1) / stored["ep_lengths"].sum(1))
    assert list(stored["coverage"]) == [coverage(e) for e, _ in seen] and np.isnan(stored["LGR_z"]).all()
    with open(tmp_path / "log" / "progress.csv") as file:
        rows = [row for row in csv.DictReader(file) if row.get("eval/mean_reward")]
    assert [int(r["time/total_timesteps"]) for r in rows] == [60, 120]
    for row, f, cells in zip(rows, stored["F"], stored["coverage"]):
        assert float(row["eval/F"]) == pytest.approx(f) and float(row["eval/coverage"]) == cells, "in SB3's own dump"


def test_position_keys_default_to_the_eval_envs_layout_and_metrics_are_empty_without_positions(tmp_path):
    from sb3_vgcrl.metrics import Rollouts
    from sb3_vgcrl.zoo.hyperparams import RunConfig
    from sb3_vgcrl.zoo.run_metrics import model_metrics, training_metrics
    from tests.helpers import pendulum

    keys = {}
    for name, make in [("cheetah", lambda: Monitor(cheetah(episode_steps=20))),
                       ("pendulum", lambda: Monitor(pendulum(episode_steps=20)))]:
        callback = IntrinsicEvalCallback(DummyVecEnv([make]), n_eval_episodes=1, eval_freq=20)
        assert callback.position_keys is None
        model = VGCRLSAC("MultiInputPolicy", make().env, seed=0, device="cpu", **TINY_SAC)
        model.learn(20, callback=callback)
        keys[name] = callback.position_keys
    assert keys == {"cheetah": ("x_position",), "pendulum": ()}
    # without positions and target states an evaluation has no metrics besides F; with positions, coverage
    config = RunConfig.from_hyperparams({})
    bare = Rollouts(np.zeros((1, 2), np.float32), [np.zeros((3, 2))], [np.zeros((3, 4))], [np.zeros((3, 0))])
    assert training_metrics(None, bare, "Pendulum-v1", config) == {}
    assert model_metrics(None, bare, "Pendulum-v1", config) == {"coverage": None, "distance": None, "LGR_z": None, "LGR_v": None}
    placed = Rollouts(bare.latents, bare.goals, bare.observations, [np.array([[0.2], [1.5], [1.7]])])
    assert training_metrics(None, placed, "HalfCheetah-v4", config) == {"coverage": 2, "distance": pytest.approx(1.5),
                                                                         "LGR_z": None, "LGR_v": None}
