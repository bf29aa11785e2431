# Ant-v4 |G| = 2 over seeds (issue 37, items 1 and 3): the paper's q(z|s), which reads the policy's observation, with
# learned std + P-HER + spectral norm 2 at the paper's one update per env step (a named variant for Table 5), and
# the shipped preset (`preset`: the pilot's winner, benchmarks/results/ant_pilot). Seeds 0, 1, 2, chosen before
# the runs; 200k steps; an evaluation (10 episodes, 16 LGR targets) and a checkpoint every 10k steps.
#   python -m sb3_vgcrl.sweep ant -f benchmarks/runs --num-cpus 2 --publish benchmarks/results/ant
# (two trials at a time, one torch thread each; the same command continues the grid after any stop, and on a
# fresh machine skips the trials already published in benchmarks/results/ant)
name: ant
envs: [Ant-v4]
latent_dims: [2]
seeds: [0, 1, 2]
n_timesteps: 200000
eval_freq: 10000
eval_episodes: 10
save_freq: 10000
variants:
  # the shipped Ant-v4 preset, the pilot's winner: q over the torso's x-y velocity, 1 update per 8 env steps
  preset: {}
  # the paper's q(z|s) over the whole observation at one update per env step (spelled out: the preset differs)
  obs: {goal_info_keys: null, goal_indices: null, train_freq: 1, gradient_steps: 1,
        posterior: {family: gaussian, std: learned, mapping: mlp}, n_sampled_goal: 4, spectral_norm: 2.0}
