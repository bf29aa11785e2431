"""Print setup.cfg's floors of torch, Stable-Baselines3 and Gymnasium as exact pins (one per line):
what .ci/run installs in its minimum-versions venv, so that the declared floors are the tested ones."""

import configparser
import pathlib
import re

config = configparser.ConfigParser()
config.read(pathlib.Path(__file__).resolve().parents[1] / "setup.cfg")
for line in config["options"]["install_requires"].split("\n"):
    match = re.fullmatch(r"\s*(torch|stable-baselines3|gymnasium(\[\w+\])?)>=([\w.]+).*", line)
    if match:
        print(f"{match.group(1)}=={match.group(3)}")
