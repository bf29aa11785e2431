# What makes Ant-v4 skills travel (issue 37, item 2): one lever at a time from a base of q over the torso's
# x-y velocity (observation entries 13-14, learned std, P-HER, spectral norm 2), 1000-step episodes and one
# gradient step per 4 env steps. Seed 0 for every variant (chosen before the runs); 200k env steps each;
# an evaluation every 20k (10 episodes, 16 LGR targets) and a checkpoint with it.
#   python -m sb3_vgcrl.sweep sb3_vgcrl/data/grids/ant_pilot.yml -f benchmarks/runs --num-cpus 2 \
#       --publish benchmarks/results/ant_pilot
# (two trials at a time, one torch thread each; the same command continues the grid after any stop, and on a
# fresh machine skips the trials already published). Coverage and distance are measured afterwards by
# benchmarks/ant_coverage.py, never optimised. Variants are listed in the order they run.
name: ant_pilot
envs: [Ant-v4]
latent_dims: [2]
seeds: [0]
n_timesteps: 200000
eval_freq: 20000
eval_episodes: 10
save_freq: 20000
variants:
  # q over the torso's x-y velocity, 1 update per 4 env steps: the base
  vel_r4: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 4, gradient_steps: 1}
  # the update ratio: 1 per 8 env steps
  vel_r8: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 8, gradient_steps: 1}
  # q's std fixed (log sigma 0 in u space), as braxlines' VGCRL
  vel_fixed_r4: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 4, gradient_steps: 1,
                 posterior: {family: gaussian, std: fixed, fixed_log_std: 0.0, mapping: mlp}}
  # q over the torso's x-y position (the preset's q before this pilot) at the base's ratio
  pos_r4: {goal_indices: null, goal_info_keys: [x_position, y_position], train_freq: 4, gradient_steps: 1}
  # 200-step episodes (METRA's and DADS's length)
  vel_ep200_r4: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 4, gradient_steps: 1,
                 env_kwargs: {terminate_when_unhealthy: false, max_episode_steps: 200}}
  # 1 update per env step (the preset's ratio before this pilot)
  vel_r1: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 1, gradient_steps: 1}
  # second round (after the first six), one lever at a time from vel_r8, the best per core-hour:
  # 200-step episodes
  vel_ep200_r8: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 8, gradient_steps: 1,
                 env_kwargs: {terminate_when_unhealthy: false, max_episode_steps: 200}}
  # q over the torso's x-y velocity and its x-y position together (g = (vx, vy, x, y))
  vel_pos_r8: {goal_indices: [13, 14], goal_info_keys: [x_position, y_position], train_freq: 8, gradient_steps: 1}
  # q's input scaled x5, as braxlines' VGCRL (posterior.input_scale)
  vel_x5_r8: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 8, gradient_steps: 1,
              posterior: {family: gaussian, std: learned, mapping: mlp, input_scale: 5.0}}
  # third round (fourteenth session), q's mean mapping, from vel_r8: the paper's GCRL special cases on the
  # velocity, identity mapping mu(g) = g (each z asks for a torso velocity atanh(z) in m/s); with the std
  # fixed (log sigma 0: q has no parameters, as GCRL) and learned (adaptive-variance GCRL)
  vel_id_fixed_r8: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 8, gradient_steps: 1,
                    posterior: {family: gaussian, std: fixed, fixed_log_std: 0.0, mapping: identity}}
  vel_id_r8: {goal_info_keys: null, goal_indices: [13, 14], train_freq: 8, gradient_steps: 1,
              posterior: {family: gaussian, std: learned, mapping: identity}}
