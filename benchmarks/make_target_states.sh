#!/usr/bin/env bash
# Trains one velocity-conditioned expert per robot (on v4; v4 and v5 share the dynamics and the
# observation prefix the expert reads) and writes the shipped v4 and v5 target-state sets from it.
# Ant and Humanoid experts train on speeds along +x only (`experts train --rotate`); `collect` rotates
# their steady-gait states about the vertical axis to each target's direction (the dynamics are the same).
# Resumable: the same command continues each expert from its newest checkpoint, which lives in
# benchmarks/results/experts/checkpoints/<Env>/ so that it can be committed between sessions (the model;
# its replay buffer, as large as the filled buffer, is git-ignored and refilled by the policy when missing).
# Usage: bash benchmarks/make_target_states.sh [ROBOT ...]   (default: HalfCheetah Ant Humanoid)
# Budgets: STEPS_HalfCheetah=... STEPS_Ant=... STEPS_Humanoid=... override the ones below.
# Two cores: run `... HalfCheetah Humanoid` and `... Ant` side by side (one torch thread each).
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} PYTHONWARNINGS=ignore
declare -A steps=([HalfCheetah]=${STEPS_HalfCheetah:-400000} [Ant]=${STEPS_Ant:-1000000} [Humanoid]=${STEPS_Humanoid:-2000000})
# HalfCheetah: the 7 speeds of the paper's grid; Ant: the 10 speeds of the x-y grid, rotated; Humanoid:
# speeds up to 0.75 m/s (the 9 targets of {-0.5, 0, 0.5}^2; up to 1.5 m/s before the sixth session), rotated.
# Ant trains without the env's termination on its height (with it, its expert learned to stand still on every
# speed, 240k steps), ends an episode when the torso tilts past 90 degrees (without that, it tried to move at
# 1 m/s, flipped onto its back within 50-500 steps and stayed there at no cost, 230k steps), earns exactly 1 per
# step for standing still on every target (--alive-bonus per-target) and pays about |v* - v| (--penalty-beta 0.1):
# with one bonus of 3.33 for all targets and Huber's v*^2/2, tracking a slow target gained little against the
# risk of a fall, and at 390k steps (130k of them with the tilt limit) it stood still on every speed. From 290k
# steps of that fresh start on it also pays the env's control cost (--ctrl-cost env, 0.5 sum a^2; its buffer
# rewritten): at 280k it again stood still on every speed, and fell within 50-170 steps whenever it tried to
# move (full-torque actions).
# At 510k steps of that run the Ant still stood still on every speed (its checkpoint is in the history, at d78bd94).
# Fresh start (fifth session): the speed in any direction (--speed-only; collect turns each state by its own velocity
# onto its target's direction) under Ant-v4's own termination. With the per-target bonus and penalty beta 0.1 its
# reward below the target speed is then Ant-v4's own (1 + speed - 0.5 sum a^2), a task SAC is known to learn, capped
# at the target; the earlier runs also paid for every m/s of sideways drift.
# Humanoid's alive bonus is 5, its env's own healthy reward (with 'auto', 1.91, it still fell after 85-272 steps at
# 410k; from 440k on, its replay buffer rewritten for the new bonus by experts.retask_replay_buffer). That run (speeds
# up to 1.5 m/s along +x) reached 830k steps, kept 5 targets whose LGR_v was worse than standing still's, and collapsed
# when continued without its buffer (its checkpoint is in the history, at becc940).
# Fresh start (sixth session, 2026-12-17): the speed in any direction, as the Ant's, up to 0.75 m/s (the 9 targets of
# {-0.5, 0, 0.5}^2 that the issue asks for at least), its env's healthy reward 5, beta 0.1 and its own control cost.
# At its 1M budget (2026-12-19) it walked steadily only at 0.71 m/s (4 of the 9 targets, LGR_v 0.95 of standing
# still's) and fell within 500 steps at 0 and 0.5 m/s: no set shipped, budget raised to 2M (the same command continues).
# The shipped Humanoid sets come from its 1,207,201-step checkpoint (eleventh session, 2026-12-19; 21/49 targets, the 9
# of {-0.5, 0, 0.5}^2 among them), by this script's collect command on that checkpoint (benchmarks/results/experts/
# README.md has the commands); at the 2M budget the script rewrites them from the final expert.
# HalfCheetah: the shipped sets come from a 150k-step expert with Huber's beta 1 (the paper's HuberLoss), whose
# forward gaits ran 0.34-0.94 m/s slow at 0.5-2 m/s: 0.5 (v* - v)^2 is 0.06 per step at 0.34 m/s off, too little
# to track by. Fresh start (seventh session, 2026-12-17): beta 0.1 (about |v* - v|, as Ant and Humanoid), 400k steps.
# Humanoid's collect rolls out up to 20 episodes per speed, not 5: at 1-1.12 m/s (beyond its 0.75 m/s training speeds)
# only part of its strides reach within 0.3 m/s of the target, and more episodes find enough of them (issue 21:
# "as many more as the expert reaches"; 17/49 targets with 5 at 1,207,201 steps, 21/49 with 20).
declare -A collect=([HalfCheetah]="" [Ant]="" [Humanoid]="--episodes-per-target 20")
declare -A task=([HalfCheetah]="--penalty-beta 0.1" [Ant]="--rotate --speed-only --alive-bonus per-target --penalty-beta 0.1 --ctrl-cost env"
                 [Humanoid]="--rotate --speed-only --max-speed 0.75 --alive-bonus 5 --penalty-beta 0.1 --ctrl-cost env")
robots=("${@:-HalfCheetah Ant Humanoid}")
mkdir -p experts benchmarks/results/experts
for robot in ${robots[@]}; do
  expert="experts/$robot-v4.zip"
  # shellcheck disable=SC2086  # task holds several flags
  python -m sb3_vgcrl.experts train --env "$robot-v4" -n "${steps[$robot]}" --learning-starts 5000 -o "$expert" \
    --checkpoints "benchmarks/results/experts/checkpoints/$robot-v4" ${task[$robot]}
  cp "experts/$robot-v4.json" "benchmarks/results/experts/$robot-v4.json"
  for version in v4 v5; do
    set_file="sb3_vgcrl/data/target_states_$robot-$version.npz"
    # shellcheck disable=SC2086  # collect holds several flags, or none
    if ! python -m sb3_vgcrl.experts collect --env "$robot-$version" --model "$expert" -o "$set_file" ${collect[$robot]}; then
      # no target reached: ship no set (LGR is then skipped for this env) rather than states off their targets
      rm -f "$set_file"
      echo "$robot-$version: no target-state set" >&2
    fi
  done
done
