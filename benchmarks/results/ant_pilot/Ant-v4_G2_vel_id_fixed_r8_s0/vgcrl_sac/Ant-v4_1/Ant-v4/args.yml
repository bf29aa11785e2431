algo: vgcrl_sac
conf_file: null
device: auto
env: Ant-v4
env_kwargs: null
eval_env_kwargs: null
eval_episodes: 10
eval_freq: 20000
eval_lgr_targets: 16
eval_target_states: auto
gym_packages: []
hyperparams:
- goal_info_keys:null
- goal_indices:[13, 14]
- train_freq:8
- gradient_steps:1
- 'posterior:{"family": "gaussian", "std": "fixed", "fixed_log_std": 0.0, "mapping":
  "identity"}'
- latent_dim:2
keep_replay_buffers: 1
log_folder: /work/runs-pilot3/ant_pilot/Ant-v4_G2_vel_id_fixed_r8_s0
log_interval: -1
n_eval_envs: 1
n_timesteps: 200000
num_threads: 1
progress: false
resume: null
save_freq: 20000
save_replay_buffer: true
seed: 0
target_timesteps: 200000
tensorboard_log: /work/runs-pilot3/ant_pilot/Ant-v4_G2_vel_id_fixed_r8_s0/tensorboard
track: false
trained_agent: ''
truncate_last_trajectory: true
uuid: false
vec_env: dummy
verbose: 0
wandb_entity: null
wandb_project_name: sb3
wandb_tags: []
