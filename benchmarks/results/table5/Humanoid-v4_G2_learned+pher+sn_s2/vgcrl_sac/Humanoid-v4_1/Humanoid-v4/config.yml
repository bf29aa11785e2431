batch_size: 256
env_kwargs:
  terminate_when_unhealthy: false
goal_indices: null
goal_info_keys: null
goal_selection_strategy: future
gradient_steps: 1
latent_dim: 2
learning_starts: 10000
n_envs: 1
n_sampled_goal: 4
n_timesteps: 200000
normalize: false
policy: MultiInputPolicy
posterior:
  family: gaussian
  std: learned
  mapping: mlp
prior: uniform
relabel_latent: sample
spectral_norm: 2.0
train_freq: 1
