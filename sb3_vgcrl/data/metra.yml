# Presets with METRA's objective (issue 47): `python -m sb3_vgcrl.train --env PointMaze_Medium-v3 -conf metra`.
# Same format as vgcrl_sac.yml; phi reads the goal features g (a maze's x-y, the Ant's torso x-y), z is uniform
# on the unit circle, nothing is relabelled, and phi and lambda train at 1e-4 with METRA's mean constraint.

# The fixed-start maze grid's METRA variant (sb3_vgcrl/data/grids/maze_objectives.yml): phi 2 x 256 (the issue's
# pilot), 1 SAC and phi update per 4 env steps.
PointMaze_Medium-v3:
  n_timesteps: 100000
  policy: MultiInputPolicy
  learning_starts: 6000
  batch_size: 256
  objective: metra
  prior: sphere
  latent_dim: 2
  metra: {hidden_sizes: [256, 256]}
  train_freq: 4
  gradient_steps: 1

# Ant at METRA's kind of budget (issue 47, item 4): phi over the torso's x-y (from info), 200-step episodes,
# 1 update per 8 env steps, METRA's phi (2 x 1024).
Ant-v4:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  objective: metra
  prior: sphere
  latent_dim: 2
  goal_indices: null
  goal_info_keys: [x_position, y_position]
  train_freq: 8
  gradient_steps: 1
  env_kwargs: {terminate_when_unhealthy: false, max_episode_steps: 200}
