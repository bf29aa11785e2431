# The paper's Table 5 grid (Choi et al. 2021, appendix): 3 envs x 4 goal sizes x 8 variants x 3 seeds
# = 288 runs of 1M steps. Far beyond one machine: run it on a Ray cluster,
#   python -m sb3_vgcrl.sweep sb3_vgcrl/data/grids/table5.yml --address auto
# and the same command again continues whatever stopped. The variants are sb3_vgcrl.experiments.sweep.VARIANTS:
# q's family and std (fixed log std 0, learned, GMM with K = 8), P-HER on or off, spectral norm c = 2 or off.
name: table5
envs: [HalfCheetah-v4, Ant-v4, Humanoid-v4]
latent_dims: [2, 5, 10, 20]
variants: [fixed, fixed+pher, learned, learned+pher, learned+sn, learned+pher+sn, gmm, gmm+pher]
seeds: [0, 1, 2]
n_timesteps: 1000000
eval_freq: 25000
eval_episodes: 10
eval_lgr_targets: 16
save_freq: 50000
# the paper's q(z|s) over the policy's observation at one update per env step (the Ant and Humanoid presets
# differ: their q reads the torso's x-y velocity, at 1 update per 8 env steps)
env_hyperparams:
  Ant-v4: {goal_indices: null, goal_info_keys: null, train_freq: 1, gradient_steps: 1}
  Humanoid-v4: {goal_indices: null, goal_info_keys: null, train_freq: 1, gradient_steps: 1}
