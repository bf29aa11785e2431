# VGCRL-SAC hyperparameters in rl-zoo's format: one entry per env id.
# `python -m sb3_vgcrl.train --env ENV` reads this file (or the one given with -conf).
#
# Keys beyond SAC's (see sb3_vgcrl/hyperparams.py for the full list and types):
#   prior, latent_dim            p(z): "uniform" box [-1,1]^G (latent_dim = G) or "categorical" (K)
#   goal_indices, goal_info_keys goal features g = phi(s): observation indices, scalar info entries, or both
#   step_reward                  the env's reported reward: "episode" (default), "step" or "off"
#   posterior                    q(z|g): family, std, mapping, ... (sb3_vgcrl.posterior.PosteriorConfig)
#   spectral_norm                Lipschitz scale c of every layer of q (0 = off); the paper uses 2.0
#   n_sampled_goal, goal_selection_strategy, relabel, relabel_latent   P-HER
#   posterior_learning_rate, posterior_batch_size, posterior_gradient_steps          training of q
#
# Early termination (decision): off for the locomotion envs. The reward log q(z|s') - log p(z)
# is negative wherever q finds z unlikely, so ending an episode when the robot falls would
# reward falling. Episodes end by the time limit only.

# Quick start: a visible result in a few minutes on 2 CPU cores (dimension 0 is calm, 1 windy).
WindyPointMass2D-v0:
  n_timesteps: 15000
  policy: MultiInputPolicy
  learning_starts: 1000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  goal_indices: [0, 1]
  posterior: {family: gaussian, std: learned, mapping: identity, tanh: false}
  spectral_norm: 0.0
  n_sampled_goal: 4
  relabel_latent: mode

WindyPointMass10D-v0:
  n_timesteps: 200000
  policy: MultiInputPolicy
  learning_starts: 1000
  batch_size: 256
  prior: uniform
  latent_dim: 10
  goal_indices: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  posterior: {family: gaussian, std: learned, mapping: identity, tanh: false}
  spectral_norm: 0.0
  n_sampled_goal: 4
  relabel_latent: mode

HalfCheetah-v4:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample

Ant-v4:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  # q reads the torso's x-y velocity (observation entries 13-14), and SAC takes 1 gradient step per 8 env
  # steps: issue 37's pilots (benchmarks/results/ant_pilot) chose this by cells per core-hour. q over the
  # x-y position (goal_info_keys: [x_position, y_position]) and the paper's q over the whole observation
  # (goal_indices: null) are the `ant` grid's other variants.
  goal_indices: [13, 14]
  train_freq: 8
  gradient_steps: 1
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
  env_kwargs: {terminate_when_unhealthy: false}

Humanoid-v4:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  # As Ant (issue 37): the torso's x-y velocity (observation entries 22-23), 1 gradient step per 8 env steps.
  goal_indices: [22, 23]
  train_freq: 8
  gradient_steps: 1
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
  env_kwargs: {terminate_when_unhealthy: false}

# MuJoCo v5 (Gymnasium's current versions): the same settings as v4. v5 observations keep the
# velocity indices of v4 (LGR_v); Ant-v5 and Humanoid-v5 also append contact forces by default.
HalfCheetah-v5:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample

Ant-v5:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  goal_indices: [13, 14]
  train_freq: 8
  gradient_steps: 1
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
  env_kwargs: {terminate_when_unhealthy: false}

Humanoid-v5:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  goal_indices: [22, 23]
  train_freq: 8
  gradient_steps: 1
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
  env_kwargs: {terminate_when_unhealthy: false}

# Planar hoppers: g = the whole observation (as HalfCheetah); no early termination on a fall.
Hopper-v5:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
  env_kwargs: {terminate_when_unhealthy: false}

Walker2d-v5:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
  env_kwargs: {terminate_when_unhealthy: false}

# Gymnasium-Robotics mazes (GoalEnvs): g = the env's achieved_goal (the x-y position); the policy
# sees the env's observation without the maze's own goal. Coverage counts maze cells.
PointMaze_UMaze-v3:
  n_timesteps: 300000
  policy: MultiInputPolicy
  learning_starts: 3000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample

PointMaze_Medium-v3:
  n_timesteps: 500000
  policy: MultiInputPolicy
  learning_starts: 6000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample

AntMaze_UMaze-v5:
  n_timesteps: !!float 1e6
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample

# Any other env id: a Box-observation env (g = the whole observation) or a GoalEnv (g = achieved_goal),
# with the package's VGCRL settings. The run says that it used this entry.
default:
  n_timesteps: 100000
  policy: MultiInputPolicy
  learning_starts: 10000
  batch_size: 256
  prior: uniform
  latent_dim: 2
  posterior: {family: gaussian, std: learned, mapping: mlp}
  spectral_norm: 2.0
  n_sampled_goal: 4
  goal_selection_strategy: future
  relabel_latent: sample
