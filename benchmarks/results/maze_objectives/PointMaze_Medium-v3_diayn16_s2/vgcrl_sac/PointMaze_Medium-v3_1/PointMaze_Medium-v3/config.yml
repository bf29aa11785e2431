batch_size: 256
env_kwargs:
  maze_map:
  - - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
  - - 1
    - r
    - 0
    - 1
    - 1
    - 0
    - 0
    - 1
  - - 1
    - 0
    - 0
    - 1
    - 0
    - 0
    - 0
    - 1
  - - 1
    - 1
    - 0
    - 0
    - 0
    - 1
    - 1
    - 1
  - - 1
    - 0
    - 0
    - 1
    - 0
    - 0
    - 0
    - 1
  - - 1
    - 0
    - 1
    - 0
    - 0
    - 1
    - 0
    - 1
  - - 1
    - 0
    - 0
    - 0
    - 1
    - 0
    - 0
    - 1
  - - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
    - 1
goal_selection_strategy: future
latent_dim: 16
learning_starts: 6000
n_envs: 1
n_sampled_goal: 4
n_timesteps: 100000
normalize: false
policy: MultiInputPolicy
posterior:
  family: categorical
  mapping: mlp
prior: categorical
relabel_latent: sample
spectral_norm: 2.0
