"""``python -m sb3_vgcrl.tune``: the command :mod:`sb3_vgcrl.experiments.tune`, under the name its users type."""

import sys

from sb3_vgcrl.experiments.tune import main

if __name__ == "__main__":
    sys.exit(main())
