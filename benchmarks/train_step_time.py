"""ms per ``VGCRLSAC.train`` gradient step alone (no env steps, no evaluation): HalfCheetah-v4 with 100-step
episodes, q over observation entries 0 and 8, batch 256, a 5,000-transition buffer filled by 1,200 random steps,
then 5 blocks of 100 gradient steps; prints each block's ms per step, sorted (the minimum is the least disturbed).

    OMP_NUM_THREADS=1 python benchmarks/train_step_time.py 2.0 after     # spectral norm c, a label
"""

import sys
import time

import gymnasium as gym
import torch as th

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper

th.set_num_threads(1)
spectral_norm, label = float(sys.argv[1]), sys.argv[2]
env = LatentGoalWrapper(gym.make("HalfCheetah-v4", max_episode_steps=100), prior="uniform", latent_dim=2,
                        goal_indices=[0, 8])
model = VGCRLSAC("MultiInputPolicy", env, spectral_norm=spectral_norm, seed=0, device="cpu", learning_starts=1100,
                 posterior=dict(family="gaussian", std="learned", mapping="mlp"), batch_size=256, buffer_size=5000)
model.learn(1200)
blocks = []
for _ in range(5):
    start = time.perf_counter()
    model.train(100, 256)
    blocks.append((time.perf_counter() - start) * 10)
print(label, "spectral_norm", spectral_norm, "ms per gradient step", [round(b, 1) for b in sorted(blocks)])
