# A maze where every episode starts in the same cell (issue 22, item 5): PointMaze_Medium-v3 with one reset
# cell "r" (its top-left free cell; goals, which the latent wrapper ignores, anywhere free), the shipped maze
# preset (uniform box prior, G = 2, learned-std Gaussian q, P-HER, SN c = 2) against a DIAYN-style
# categorical q over 16 skills on the same x-y, all other settings the preset's; 100k steps, seed 0.
#   python -m sb3_vgcrl.sweep sb3_vgcrl/data/grids/maze_fixed_start.yml -f benchmarks/runs --num-cpus 2 \
#       --publish benchmarks/results/maze_fixed_start
# then, for coverage and pictures (32 latents or all 16 skills; random actions beside them):
#   python benchmarks/maze_coverage.py ... (see benchmarks/results/maze_coverage/README.md)
name: maze_fixed_start
envs: [PointMaze_Medium-v3]
variants:
  preset: {}
  diayn16: {prior: categorical, latent_dim: 16, posterior: {family: categorical, mapping: mlp}}
seeds: [0]
n_timesteps: 100000
eval_freq: 10000
eval_episodes: 32
save_freq: 10000
hyperparams:
  env_kwargs:
    maze_map:
      - [1, 1, 1, 1, 1, 1, 1, 1]
      - [1, r, 0, 1, 1, 0, 0, 1]
      - [1, 0, 0, 1, 0, 0, 0, 1]
      - [1, 1, 0, 0, 0, 1, 1, 1]
      - [1, 0, 0, 1, 0, 0, 0, 1]
      - [1, 0, 1, 0, 0, 1, 0, 1]
      - [1, 0, 0, 0, 1, 0, 0, 1]
      - [1, 1, 1, 1, 1, 1, 1, 1]
