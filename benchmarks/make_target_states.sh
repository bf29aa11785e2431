#!/usr/bin/env bash
# Trains the velocity-conditioned experts and writes the shipped target-state sets.
# Budgets are what 2 CPU cores allow in a session (see each set's metadata for its tracking error).
# Usage: [VERSION=v5] bash benchmarks/make_target_states.sh [HALFCHEETAH_STEPS ANT_STEPS HUMANOID_STEPS]
# (VERSION: the MuJoCo env version, v4 by default)
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} PYTHONWARNINGS=ignore
steps=("${1:-40000}" "${2:-30000}" "${3:-20000}")
version=${VERSION:-v4}
envs=("HalfCheetah-$version" "Ant-$version" "Humanoid-$version")
mkdir -p experts benchmarks/results/experts
for i in 0 1 2; do
  env=${envs[$i]}
  python -m sb3_vgcrl.experts train --env "$env" -n "${steps[$i]}" --learning-starts 5000 -o "experts/$env.zip"
  python -m sb3_vgcrl.experts collect --env "$env" --model "experts/$env.zip" -o "sb3_vgcrl/data/target_states_$env.npz"
  cp "experts/$env.json" "benchmarks/results/experts/$env.json"
done
