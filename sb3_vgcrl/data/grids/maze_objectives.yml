# Issue 47's maze grid: the fixed-start PointMaze_Medium-v3 (maze_fixed_start's map: one reset cell "r", the
# top-left free cell) with METRA's objective beside the VGCRL preset and DIAYN's categorical q, seeds 0, 1, 2,
# 100k steps each, all other settings the shipped maze preset's. The VGCRL variants are maze_fixed_start's
# (its seed-0 runs are this grid's seed 0). METRA's: phi (2 x 256, over the maze's x-y, as the issue's pilot)
# with the code's mean constraint, z uniform on the unit circle, no relabelling, and 1 update per 4 env steps
# (the pilot's; SAC and phi alike); metra_norm: the same with the paper's constraint. Seeds chosen before the runs.
#   python -m sb3_vgcrl.sweep maze_objectives -f benchmarks/runs --num-cpus 2 --publish benchmarks/results/maze_objectives
# then coverage, distance and pictures: benchmarks/maze_coverage.py (see benchmarks/results/maze_objectives/README.md)
name: maze_objectives
envs: [PointMaze_Medium-v3]
variants:
  preset: {}
  diayn16: {prior: categorical, latent_dim: 16, posterior: {family: categorical, mapping: mlp}}
  metra: {objective: metra, prior: sphere, latent_dim: 2, metra: {hidden_sizes: [256, 256]}, train_freq: 4,
          gradient_steps: 1}
  # the same with the paper's form of the constraint, ||phi(g') - phi(g)|| <= 1 (the pilot's), added after the
  # `metra` seeds were run (2 of 3 below random actions' cells): reported beside them whatever it gives
  metra_norm: {objective: metra, prior: sphere, latent_dim: 2, metra: {hidden_sizes: [256, 256], constraint: norm},
               train_freq: 4, gradient_steps: 1}
seeds: [0, 1, 2]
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
