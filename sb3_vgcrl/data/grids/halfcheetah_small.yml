# A slice of Table 5 that fits 2 CPU cores in a few hours: HalfCheetah-v4, |G| = 2, learned std with
# P-HER with and without spectral normalisation (c = 2), and fixed std with P-HER; one seed each.
#   python -m sb3_vgcrl.sweep sb3_vgcrl/data/grids/halfcheetah_small.yml -f benchmarks/runs
name: halfcheetah_small
envs: [HalfCheetah-v4]
latent_dims: [2]
variants: [learned+pher+sn, learned+pher, fixed+pher]
seeds: [0]
n_timesteps: 100000
eval_freq: 10000
eval_episodes: 10
eval_lgr_targets: 8
save_freq: 10000
