conf_file: null
device: auto
env: WindyPointMass2D-v0
env_kwargs: null
eval_episodes: 5
eval_freq: -1
eval_lgr_targets: 16
eval_target_states: auto
gym_packages: []
hyperparams:
- policy_kwargs:dict(net_arch=[16, 16])
- spectral_norm:2.0
- learning_starts:200
- posterior:dict(family='gaussian', std='learned', mapping='mlp', hidden_sizes=[16],
  tanh=True)
log_folder: /tmp/oldlogs
log_interval: -1
n_eval_envs: 1
n_timesteps: 1200
progress: false
save_freq: -1
save_replay_buffer: false
seed: 3
tensorboard_log: ''
trained_agent: ''
uuid: false
vec_env: dummy
verbose: 1
