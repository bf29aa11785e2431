#!/usr/bin/env bash
# A short learning-quality run through the real command line: train, evaluate, plot.
# Usage: bash benchmarks/learning_quality.sh [ENV] [STEPS]   (defaults: HalfCheetah-v4 30000)
set -euo pipefail
env=${1:-HalfCheetah-v4}; steps=${2:-30000}
out=benchmarks/results/learning_${env}_${steps}
logs=$(mktemp -d)
start=$(date +%s)
python -m sb3_vgcrl.train --env "$env" -n "$steps" -f "$logs" --eval-freq $((steps / 6)) --seed 0 --verbose 0
python -m sb3_vgcrl.evaluate --env "$env" -f "$logs" --json "$logs/metrics.json" --n-episodes 10
python -m sb3_vgcrl.plot curves "$logs/vgcrl_sac/${env}_1" -o "$logs/curves.png" --metrics F LGR_z LGR_v coverage
python -m sb3_vgcrl.plot skills --env "$env" -f "$logs" --sweep 8 -o "$logs/skills.png"
mkdir -p "$out"
run="$logs/vgcrl_sac/${env}_1"
cp "$logs/metrics.json" "$logs/curves.png" "$logs/skills.png" "$run/evaluations.npz" "$run/learning_curve.png" "$out/"
cp "$run/$env/config.yml" "$out/config.yml"
python - "$out" "$start" "$env" "$steps" <<'PY'
import json, pathlib, subprocess, sys, time, platform, os
out, start, env, steps = pathlib.Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
meta = {"command": f"bash benchmarks/learning_quality.sh {env} {steps}", "wall_seconds": int(time.time()) - start,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "cores": os.cpu_count(),
        "commit": subprocess.check_output(["git", "rev-parse", "HEAD"], text=True).strip(), "platform": platform.platform()}
(out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
PY
echo "results in $out"
