"""Wall time of one training run alone against two of them at once, per torch-thread setting.

Each run is ``python -m sb3_vgcrl.train --env ENV -n STEPS --eval-freq -1`` (by default Ant-v4, 11000 steps:
10k random steps, then 1k gradient steps) in its own log folder; ``--num-threads`` is left at train's default
(1) for ``default`` and set to -1 (torch's default, one per core) for ``torch-default``. The ratio that matters
for a user who starts two runs (or the tests beside one) is side-by-side wall time / alone wall time.

    python benchmarks/side_by_side.py --out benchmarks/results/side_by_side.json
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Dict, List

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402

SETTINGS = {"default": [], "torch-default": ["--num-threads", "-1"]}


def start(args: argparse.Namespace, folder: pathlib.Path, extra: List[str]) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}  # each setting chooses its threads
    return subprocess.Popen([sys.executable, "-m", "sb3_vgcrl.train", "--env", args.env, "-n", str(args.steps), "-f",
                             str(folder), "--eval-freq", "-1", "--verbose", "0", *extra],
                            env={**env, "PYTHONWARNINGS": "ignore"}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def timed(args: argparse.Namespace, extra: List[str], n: int) -> List[float]:
    """Wall seconds of each of ``n`` runs started together."""
    with tempfile.TemporaryDirectory() as tmp:
        began = time.time()
        processes = [start(args, pathlib.Path(tmp) / str(i), extra) for i in range(n)]
        ends = []
        for process in processes:
            _, stderr = process.communicate()
            if process.returncode != 0:
                raise SystemExit(f"train failed: {stderr.decode()[-2000:]}")
            ends.append(time.time() - began)
        return [round(t, 1) for t in ends]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Ant-v4")
    parser.add_argument("--steps", type=int, default=11_000)
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    results: Dict[str, Dict[str, object]] = {}
    for name in args.settings:
        alone = timed(args, SETTINGS[name], 1)[0]
        pair = timed(args, SETTINGS[name], 2)
        results[name] = {"alone_s": alone, "side_by_side_s": pair, "ratio": round(max(pair) / alone, 3)}
        print(f"{name:14s} alone {alone:6.1f} s   side by side {pair[0]:6.1f} / {pair[1]:6.1f} s   "
              f"ratio {results[name]['ratio']:.2f}", flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps({**run_metadata(), "settings": vars(args) | {"out": str(args.out)},
                                        "results": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
