"""Fault injection: SIGINT, SIGTERM and SIGKILL sent to real training runs at several moments.

Each trial starts ``python -m sb3_vgcrl.train`` (WindyPointMass2D-v0, checkpoints with their replay
buffers every ``--save-freq`` steps), sends one signal at one moment, then checks that the run survived:

- SIGINT / SIGTERM: exit code 130 / 143, the final model loads, its replay buffer loads and belongs to it
  (``saved_at_timestep``), no temporary file is left;
- SIGKILL: every checkpoint zip in the folder is whole, the newest intact model loads;
- all: ``train --resume RUN`` then finishes the run's budget (exit 0, ``num_timesteps`` = budget) and
  leaves no temporary file of the killed process.

Moments: ``setup`` (as soon as the run folder exists, before training starts: SIGINT and SIGTERM
must then leave no folder, exit 130 / 143), ``early`` (the first finished episode, before
``learning_starts``), ``training`` (a random delay after the third episode, while it trains), ``saving`` (the first time a
temporary file of a checkpoint is seen: a signal during a save).

    python benchmarks/faults.py --trials 4 --out benchmarks/results/faults.json
    python benchmarks/faults.py --trials 10 --moments setup --out benchmarks/results/faults_setup.json
"""

import argparse
import json
import os
import pathlib
import pickle
import random
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from typing import Any, Dict, List

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402

from sb3_vgcrl import VGCRLSAC  # noqa: E402
from sb3_vgcrl.zoo.runs import newest_checkpoint  # noqa: E402

ENV = "WindyPointMass2D-v0"
SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM, "SIGKILL": signal.SIGKILL}
MOMENTS = ("setup", "early", "training", "saving")


def train_command(log_folder: pathlib.Path, args: argparse.Namespace) -> List[str]:
    return [sys.executable, "-m", "sb3_vgcrl.train", "--env", ENV, "-n", str(args.budget), "-f", str(log_folder),
            "--seed", "1", "--eval-freq", str(args.save_freq * 2), "--eval-episodes", "2", "--save-freq",
            str(args.save_freq), "--save-replay-buffer", "--verbose", "0",
            "-params", "learning_starts:200", "batch_size:64", "buffer_size:200000"]


def wait_for(moment: str, folder: pathlib.Path, process: subprocess.Popen, rng: random.Random, args) -> float:
    """Sleep until the moment comes. :return: seconds since the start."""
    start = time.time()
    if moment == "setup":
        while not folder.is_dir() and process.poll() is None:
            time.sleep(0.001)
    elif moment == "early":
        monitor = folder / "0.monitor.csv"
        while process.poll() is None and not (monitor.exists() and len(monitor.read_text().splitlines()) > 2):
            time.sleep(0.005)
    elif moment == "training":  # past learning_starts (3 episodes of 100 steps), then a random delay
        monitor = folder / "0.monitor.csv"
        while process.poll() is None and not (monitor.exists() and len(monitor.read_text().splitlines()) > 4):
            time.sleep(0.01)
        time.sleep(rng.uniform(args.min_delay, args.max_delay))
    else:
        while process.poll() is None and time.time() - start < 300:
            if folder.is_dir() and any(p.name.startswith(".rl_model") and ".tmp-" in p.name for p in folder.iterdir()):
                break
            time.sleep(0.001)
    return time.time() - start


def temp_files(folder: pathlib.Path) -> List[str]:
    return sorted(p.name for p in folder.rglob(".*.tmp-*"))


def check_stopped(folder: pathlib.Path, signame: str, returncode: int) -> List[str]:
    problems = []
    expected = 128 + int(SIGNALS[signame])
    if returncode != expected:
        problems.append(f"exit {returncode}, expected {expected}")
    try:
        model = VGCRLSAC.load(folder / f"{ENV}.zip", device="cpu")
        with open(folder / "replay_buffer.pkl", "rb") as file:
            buffer = pickle.load(file)
        if buffer.saved_at_timestep != model.num_timesteps:
            problems.append(f"buffer of step {buffer.saved_at_timestep}, model of step {model.num_timesteps}")
    except Exception as error:  # a benchmark reports every failure, whatever its kind
        problems.append(f"final files do not load: {type(error).__name__}: {error}")
    if temp_files(folder):
        problems.append(f"temporary files left: {temp_files(folder)}")
    return problems


def check_killed(folder: pathlib.Path) -> List[str]:
    problems = []
    for path in folder.glob("rl_model_*_steps.zip"):
        try:
            with zipfile.ZipFile(path) as archive:
                if archive.testzip() is not None:
                    problems.append(f"{path.name} is damaged")
        except zipfile.BadZipFile:
            problems.append(f"{path.name} is not a zip")
    checkpoint = newest_checkpoint(folder, ENV)
    if checkpoint is not None:
        try:
            VGCRLSAC.load(checkpoint, device="cpu")
        except Exception as error:
            problems.append(f"{checkpoint.name} does not load: {type(error).__name__}: {error}")
    return problems


def check_resume(folder: pathlib.Path, budget: int) -> List[str]:
    result = subprocess.run([sys.executable, "-m", "sb3_vgcrl.train", "--resume", str(folder), "--verbose", "0"],
                            capture_output=True, text=True, timeout=900)
    problems = []
    if result.returncode != 0:
        problems.append(f"resume exit {result.returncode}: {result.stderr.strip().splitlines()[-1:]}")
        return problems
    steps = VGCRLSAC.load(folder / f"{ENV}.zip", device="cpu").num_timesteps
    if steps != budget:
        problems.append(f"resumed run ended at step {steps}, budget {budget}")
    if temp_files(folder):
        problems.append(f"temporary files left after resume: {temp_files(folder)}")
    return problems


def trial(signame: str, moment: str, index: int, args, root: pathlib.Path) -> Dict[str, Any]:
    rng = random.Random(hash((signame, moment, index, args.seed)) & 0xFFFFFFFF)
    log_folder = root / f"{signame}_{moment}_{index}"
    folder = log_folder / "vgcrl_sac" / f"{ENV}_1"
    process = subprocess.Popen(train_command(log_folder, args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    at = wait_for(moment, folder, process, rng, args)
    finished_first = process.poll() is not None
    if not finished_first:
        process.send_signal(SIGNALS[signame])
    _, stderr = process.communicate(timeout=600)
    if finished_first:
        problems = [] if process.returncode == 0 else [f"exit {process.returncode} before the signal"]
    elif signame == "SIGKILL":
        problems = check_killed(folder)
    elif moment == "setup" and not folder.exists():
        expected = 128 + int(SIGNALS[signame])
        problems = [] if process.returncode == expected else [f"exit {process.returncode}, expected {expected}"]
    else:
        problems = check_stopped(folder, signame, process.returncode)
    if folder.is_dir():
        problems += check_resume(folder, args.budget)
    elif signame == "SIGKILL" or moment != "setup":
        problems.append("no run folder")
    result = {"signal": signame, "moment": moment, "trial": index, "sent_after_s": round(at, 3),
              "finished_first": finished_first, "returncode": process.returncode,
              "survived": not problems, "problems": problems}
    print(f"{signame:8} {moment:9} #{index}  after {at:6.2f} s  exit {process.returncode:4}  "
          f"{'survived' if not problems else 'FAILED: ' + '; '.join(problems)}", flush=True)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=2, help="trials per signal and moment")
    parser.add_argument("--budget", type=int, default=1500, help="env steps of each run")
    parser.add_argument("--save-freq", type=int, default=200)
    parser.add_argument("--min-delay", type=float, default=0.0, help="'training' moment: seconds after the 3rd episode")
    parser.add_argument("--max-delay", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--moments", nargs="+", default=list(MOMENTS), choices=MOMENTS, help="moments to try (all by default)")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        results = [trial(signame, moment, index, args, pathlib.Path(tmp))
                   for index in range(args.trials) for moment in args.moments for signame in SIGNALS]
    survived = sum(r["survived"] for r in results)
    summary = {f"{s} {m}": f"{sum(r['survived'] for r in results if r['signal'] == s and r['moment'] == m)}/"
                           f"{sum(1 for r in results if r['signal'] == s and r['moment'] == m)}"
               for s in SIGNALS for m in args.moments}
    print(f"survived {survived}/{len(results)}")
    if args.out is not None:
        report = {"meta": run_metadata(), "settings": vars(args) | {"out": str(args.out)},
                  "survived": survived, "tried": len(results), "by_signal_and_moment": summary, "trials": results}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")
    return 0 if survived == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
