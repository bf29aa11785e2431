conf_file: null
device: auto
env: HalfCheetah-v4
env_kwargs: null
eval_env_kwargs: null
eval_episodes: 10
eval_freq: 10000
eval_lgr_targets: 16
eval_target_states: auto
gym_packages: []
hyperparams:
- 'posterior:{"family": "gaussian", "std": "fixed", "fixed_log_std": 0.0, "mapping":
  "mlp"}'
- n_sampled_goal:4
- spectral_norm:0.0
- latent_dim:2
keep_replay_buffers: 1
log_folder: /work/main/benchmarks/runs/seeds_200k/HalfCheetah-v4_G2_fixed+pher_s2
log_interval: -1
n_eval_envs: 1
n_timesteps: 200000
num_threads: 1
progress: false
resume: null
save_freq: 10000
save_replay_buffer: true
seed: 2
target_timesteps: 200000
tensorboard_log: ''
track: false
trained_agent: ''
truncate_last_trajectory: true
uuid: false
vec_env: dummy
verbose: 0
wandb_entity: null
wandb_project_name: sb3
wandb_tags: []
