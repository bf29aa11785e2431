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
gradient_steps: 1
latent_dim: 2
learning_starts: 6000
metra:
  hidden_sizes:
  - 256
  - 256
  constraint: norm
n_envs: 1
n_timesteps: 100000
normalize: false
objective: metra
policy: MultiInputPolicy
prior: sphere
train_freq: 4
