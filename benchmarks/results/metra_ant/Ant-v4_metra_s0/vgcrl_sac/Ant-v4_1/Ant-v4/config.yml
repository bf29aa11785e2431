batch_size: 256
env_kwargs:
  terminate_when_unhealthy: false
  max_episode_steps: 200
goal_indices: null
goal_info_keys:
- x_position
- y_position
gradient_steps: 1
latent_dim: 2
learning_starts: 10000
n_envs: 1
n_timesteps: 1000000
normalize: false
objective: metra
policy: MultiInputPolicy
prior: sphere
train_freq: 8
