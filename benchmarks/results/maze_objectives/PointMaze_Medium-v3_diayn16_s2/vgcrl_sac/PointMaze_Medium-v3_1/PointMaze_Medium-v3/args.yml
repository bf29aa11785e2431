algo: vgcrl_sac
conf_file: null
device: auto
env: PointMaze_Medium-v3
env_kwargs: null
eval_env_kwargs: null
eval_episodes: 32
eval_freq: 10000
eval_lgr_targets: 16
eval_target_states: auto
gym_packages: []
hyperparams:
- 'env_kwargs:{"maze_map": [[1, 1, 1, 1, 1, 1, 1, 1], [1, "r", 0, 1, 1, 0, 0, 1],
  [1, 0, 0, 1, 0, 0, 0, 1], [1, 1, 0, 0, 0, 1, 1, 1], [1, 0, 0, 1, 0, 0, 0, 1], [1,
  0, 1, 0, 0, 1, 0, 1], [1, 0, 0, 0, 1, 0, 0, 1], [1, 1, 1, 1, 1, 1, 1, 1]]}'
- prior:"categorical"
- latent_dim:16
- 'posterior:{"family": "categorical", "mapping": "mlp"}'
keep_replay_buffers: 1
log_folder: /work/runs-maze/maze_objectives/PointMaze_Medium-v3_diayn16_s2
log_interval: -1
n_eval_envs: 1
n_timesteps: 100000
num_threads: 1
progress: false
resume: null
save_freq: 10000
save_replay_buffer: true
seed: 2
target_timesteps: 100000
tensorboard_log: /work/runs-maze/maze_objectives/PointMaze_Medium-v3_diayn16_s2/tensorboard
track: false
trained_agent: ''
truncate_last_trajectory: true
uuid: false
vec_env: dummy
verbose: 0
wandb_entity: null
wandb_project_name: sb3
wandb_tags: []
