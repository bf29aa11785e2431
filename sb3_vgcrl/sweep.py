"""``python -m sb3_vgcrl.sweep``: the command :mod:`sb3_vgcrl.experiments.sweep`, under the name its users type."""

import sys

from sb3_vgcrl.experiments.sweep import main

if __name__ == "__main__":
    sys.exit(main())
