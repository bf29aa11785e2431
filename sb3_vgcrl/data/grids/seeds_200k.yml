# Results that hold over seeds (issue 22): HalfCheetah-v4 |G| = 2 with learned std + P-HER with and without
# spectral norm (c = 2) and fixed std + P-HER, and Ant-v4 |G| = 2 with its shipped preset (learned+pher+sn);
# seeds 0, 1, 2 chosen before the runs; 200k steps each (a fifth of the paper's budget); an evaluation and a
# checkpoint every 10k steps (checkpoint zips are all kept, so they can be evaluated again on other target sets).
#   python -m sb3_vgcrl.sweep sb3_vgcrl/data/grids/seeds_200k.yml -f benchmarks/runs --num-cpus 2 \
#       --publish benchmarks/results/seeds_200k
# (two trials at a time, one torch thread each; the same command continues the grid after any stop, and on a
# fresh machine skips the trials already published in benchmarks/results/seeds_200k)
name: seeds_200k
envs: [HalfCheetah-v4, Ant-v4]
latent_dims: [2]
variants: [learned+pher+sn, learned+pher, fixed+pher]
env_variants: {Ant-v4: [learned+pher+sn]}
# the Ant-v4 preset of its day (before issue 37): q over the torso's x-y position, one update per env step
env_hyperparams: {Ant-v4: {goal_indices: null, goal_info_keys: [x_position, y_position], train_freq: 1, gradient_steps: 1}}
seeds: [0, 1, 2]
n_timesteps: 200000
eval_freq: 10000
eval_episodes: 10
save_freq: 10000
