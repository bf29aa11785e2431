"""train --track: Weights & Biases in offline mode, read back from the run's own W&B files (issue 23, item 2)."""

import json
import os
import struct
import subprocess
import sys

import numpy as np
import pytest
import yaml

from tests.helpers import ENV, TINY


def wandb_records(path):
    """The records of a W&B run file (``run-<id>.wandb``): LevelDB's log format (32 KiB blocks of
    chunks with a 7-byte header: crc, length, type) after W&B's 7-byte file header."""
    from wandb.proto import wandb_internal_pb2

    data, block, position, chunks = path.read_bytes(), 32768, 7, []
    assert data[:4] == b":W&B", "a W&B run file"
    while position + 7 <= len(data):
        if block - position % block < 7:  # a block's tail too short for a header is padding
            position += block - position % block
            continue
        _, length, kind = struct.unpack("<IHB", data[position:position + 7])
        if length == 0 and kind == 0:
            break
        chunks.append(data[position + 7:position + 7 + length])
        position += 7 + length
        if kind in (1, 4):  # a full record, or the last chunk of one
            record = wandb_internal_pb2.Record()
            record.ParseFromString(b"".join(chunks))
            chunks = []
            yield record


@pytest.mark.slow
def test_track_sends_config_metrics_and_files_in_offline_mode(tmp_path):
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "WANDB_MODE": "offline", "WANDB_SILENT": "true"}
    result = subprocess.run(
        [sys.executable, "-m", "sb3_vgcrl.train", "--env", ENV, "-n", "400", "-f", str(tmp_path), "--seed", "2",
         "--eval-freq", "200", "--eval-episodes", "2", "--verbose", "0", "--track", "--wandb-project-name", "vgcrl-test",
         "-tags", "tiny", "ci", *TINY], capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    run_id = (run / ENV / "wandb_run_id.txt").read_text().strip()
    (wandb_file,) = run.glob(f"wandb/offline-run-*-{run_id}/run-{run_id}.wandb")
    records = list(wandb_records(wandb_file))
    kinds = [r.WhichOneof("record_type") for r in records]
    (start,) = [r.run for r in records if r.WhichOneof("record_type") == "run"]
    assert start.project == "vgcrl-test" and {"tiny", "ci"} <= set(start.tags)
    config = {item.key: json.loads(item.value_json) for r in records if r.WhichOneof("record_type") == "config"
              for item in r.config.update}
    config.update({item.key: json.loads(item.value_json) for item in start.config.update})
    assert config["env"] == ENV and config["seed"] == 2 and config["track"] is True
    assert config["hyperparams"]["batch_size"] == 32, "the resolved hyperparameters, as config.yml has them"
    assert config["hyperparams"] == yaml.safe_load((run / ENV / "config.yml").read_text())

    history = [{item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in r.history.item}
               for r in records if r.WhichOneof("record_type") == "history"]
    logged = {key for row in history for key in row}
    assert {"train/actor_loss", "train/critic_loss", "train/posterior_loss", "rollout/ep_rew_mean", "time/fps", "eval/F",
            "eval/F_sem"} <= logged, logged
    evaluations = np.load(run / "evaluations.npz")
    eval_rows = [row for row in history if "eval/F" in row]
    np.testing.assert_allclose([row["eval/F"] for row in eval_rows], evaluations["F"], rtol=1e-6)
    assert [row["_step"] for row in eval_rows] == list(evaluations["timesteps"]), "at the env step of each evaluation"

    sent = {f.path for r in records if r.WhichOneof("record_type") == "files" for f in r.files.files}
    assert {f"{ENV}.zip", "evaluations.npz", f"{ENV}/config.yml", f"{ENV}/args.yml"} <= sent, sent
    assert "exit" in kinds, "the W&B run was finished"


def test_track_without_wandb_is_one_line_and_exit_2(tmp_path):
    code = ("import sys; sys.modules['wandb'] = None; from sb3_vgcrl.zoo.train import main; "
            f"sys.exit(main(['--env', '{ENV}', '-f', {str(tmp_path)!r}, '--track']))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "error: --track: needs Weights & Biases; install it with pip install -e \".[track]\" (or pip install wandb)"]
    assert not (tmp_path / "vgcrl_sac").exists()


@pytest.mark.slow
def test_track_without_a_wandb_login_is_one_line_and_exit_2_before_any_folder(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("WANDB_") and k != "NETRC"}
    env.update(HOME=str(home), PYTHONWARNINGS="ignore")
    command = [sys.executable, "-m", "sb3_vgcrl.train", "--env", ENV, "-f", str(tmp_path / "logs"), "--track", "-n", "300"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --track: no W&B login found") and "wandb login" in lines[0]
    assert not (tmp_path / "logs").exists(), "refused before the run folder was made"
    (home / ".netrc").write_text("machine api.wandb.ai\n  login user\n  password " + "0" * 40 + "\n")
    (home / ".netrc").chmod(0o600)
    found = subprocess.run([sys.executable, "-c", "from sb3_vgcrl.zoo.tracking import wandb_login_found as f; print(f())"],
                           capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert found.stdout.strip() == "True", "the netrc entry wandb login writes is a login"
    offline = subprocess.run([sys.executable, "-c", "from sb3_vgcrl.zoo.tracking import wandb_login_found as f; print(f())"],
                             capture_output=True, text=True, timeout=120, env={**env, "WANDB_MODE": "offline",
                                                                                 "HOME": str(tmp_path)}, cwd=tmp_path)
    assert offline.stdout.strip() == "True", "offline runs need no login"
