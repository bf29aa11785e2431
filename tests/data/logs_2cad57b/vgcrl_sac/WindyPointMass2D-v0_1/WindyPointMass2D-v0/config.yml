batch_size: 256
env_kwargs: {}
goal_indices:
- 0
- 1
latent_dim: 2
learning_starts: 200
n_sampled_goal: 4
n_timesteps: 1200
policy: MultiInputPolicy
policy_kwargs:
  net_arch:
  - 16
  - 16
posterior:
  family: gaussian
  std: learned
  mapping: mlp
  hidden_sizes:
  - 16
  tanh: true
prior: uniform
relabel_latent: mode
spectral_norm: 2.0
