# Table 5 beyond |G| = 2 (issue 45): the paper's best Gaussian row, learned std + P-HER + spectral norm c = 2,
# with q(z|s) over the policy's observation at one update per env step (as table5.yml and the `ant` grid's `obs`
# variant), for HalfCheetah-v4 and Ant-v4 at |G| = 5 and 10 (seed 0) and Humanoid-v4 at |G| = 2 (seeds 0, 1, 2).
# Seeds chosen before the runs; 200k steps (a fifth of the paper's 1M); an evaluation (10 episodes, 16 LGR
# targets) and a checkpoint every 10k steps. The cells run in the order below, two at a time:
#   python -m sb3_vgcrl.sweep table5_beyond -f benchmarks/runs --num-cpus 2 --publish benchmarks/results/table5
# (one torch thread each; the same command continues the grid after any stop, from each trial's checkpoint, and
# on a fresh machine skips the trials already published in benchmarks/results/table5)
name: table5_beyond
cells:
  - {env: Humanoid-v4, latent_dim: 2, seed: 0}
  - {env: HalfCheetah-v4, latent_dim: 5, seed: 0}
  - {env: Ant-v4, latent_dim: 5, seed: 0}
  - {env: HalfCheetah-v4, latent_dim: 10, seed: 0}
  - {env: Ant-v4, latent_dim: 10, seed: 0}
  - {env: Humanoid-v4, latent_dim: 2, seed: 1}
  - {env: Humanoid-v4, latent_dim: 2, seed: 2}
variants: [learned+pher+sn]
n_timesteps: 200000
eval_freq: 10000
eval_episodes: 10
eval_lgr_targets: 16
save_freq: 10000
# the Ant and Humanoid presets read the torso's x-y velocity at 1 update per 8 env steps: the paper's q reads
# the observation at one update per env step
env_hyperparams:
  Ant-v4: {goal_indices: null, goal_info_keys: null, train_freq: 1, gradient_steps: 1}
  Humanoid-v4: {goal_indices: null, goal_info_keys: null, train_freq: 1, gradient_steps: 1}
