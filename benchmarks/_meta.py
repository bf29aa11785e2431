"""Metadata stamped on every benchmark result: command, machine, date, commit, versions."""

import datetime
import importlib.metadata
import os
import platform
import subprocess
import sys
from typing import Any, Dict


def run_metadata() -> Dict[str, Any]:
    def git(*args: str) -> str:
        try:
            return subprocess.check_output(["git", *args], text=True, stderr=subprocess.DEVNULL).strip()
        except (OSError, subprocess.CalledProcessError):
            return "unknown"

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import gymnasium
    import stable_baselines3
    import torch

    try:  # MuJoCo's contact dynamics differ between its releases (and CPUs): chaotic rollouts differ with them
        mujoco = importlib.metadata.version("mujoco")
    except importlib.metadata.PackageNotFoundError:
        mujoco = "not installed"

    return {
        "command": " ".join(["python", *sys.argv]),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": git("rev-parse", "HEAD"),
        # Changes to results files (an earlier run of the same batch) do not make the code dirty.
        "dirty": bool(git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!benchmarks/results")),
        "machine": {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "versions": {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
                     "mujoco": mujoco},
        "torch_threads": torch.get_num_threads(),
    }
