name: halfcheetah_small
envs:
- HalfCheetah-v4
latent_dims:
- 2
variants:
  learned+pher+sn:
    posterior:
      family: gaussian
      std: learned
      mapping: mlp
    n_sampled_goal: 4
    spectral_norm: 2.0
  learned+pher:
    posterior:
      family: gaussian
      std: learned
      mapping: mlp
    n_sampled_goal: 4
    spectral_norm: 0.0
  fixed+pher:
    posterior:
      family: gaussian
      std: fixed
      fixed_log_std: 0.0
      mapping: mlp
    n_sampled_goal: 4
    spectral_norm: 0.0
seeds:
- 0
n_timesteps: 100000
eval_freq: 10000
eval_episodes: 10
eval_lgr_targets: 8
save_freq: 10000
trials:
- HalfCheetah-v4_G2_learned+pher+sn_s0
- HalfCheetah-v4_G2_learned+pher_s0
- HalfCheetah-v4_G2_fixed+pher_s0
