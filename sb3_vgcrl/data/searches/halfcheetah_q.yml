# A search over q's settings on HalfCheetah-v4 |G| = 2 (learned std, P-HER): 24 trials of 100k steps, ASHA
# stopping from 20k steps on, by F. On 2 cores about 10 core-hours at most; far less as ASHA stops trials.
#   python -m sb3_vgcrl.tune sb3_vgcrl/data/searches/halfcheetah_q.yml -f logs/search --num-cpus 2
name: halfcheetah_q
env: HalfCheetah-v4
n_timesteps: 100000
eval_freq: 10000
eval_episodes: 10
seed: 0
hyperparams: {latent_dim: 2}
space:
  posterior_learning_rate: {loguniform: [1.0e-5, 1.0e-3]}
  spectral_norm: {choice: [0.0, 1.0, 2.0, 4.0]}
  posterior.log_std_min: {uniform: [-3.0, -0.5]}
  posterior.log_std_max: {uniform: [0.5, 3.0]}
  n_sampled_goal: {choice: [0, 2, 4, 8]}
  relabel_latent: {choice: [sample, mode]}
  ent_coef: {choice: [auto, 0.05, 0.2]}
num_samples: 24
metric: F
mode: max
asha: {grace_period: 20000, reduction_factor: 3}
