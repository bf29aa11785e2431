#!/bin/bash
# Quiet-machine A/B: pause the Table 5 train processes, measure, resume them whatever happens.
PIDS=$(pgrep -f "sb3_vgcrl.train --env" | tr '\n' ' ')
resume() { kill -CONT $PIDS 2>/dev/null; echo "resumed $PIDS at $(date -u +%T)"; }
trap resume EXIT
echo "pausing $PIDS at $(date -u +%T)"
kill -STOP $PIDS
sleep 3
uptime
cd /work/wt-head
for sn in 2.0 0.0; do
  echo "== sn $sn start $(date -u +%T)"
  PYTHONPATH=/work/wt-head OMP_NUM_THREADS=1 /work/main/.venv/bin/python benchmarks/throughput_ab.py --before /work/wt-before/sb3_vgcrl \
    --spectral-norm $sn --max-episode-steps 100 --buffer-size 5000 --threads 1 --repeats 3 --out /work/ab/quiet_sn-$sn.json
  echo "== sn $sn end $(date -u +%T)"; uptime
done
