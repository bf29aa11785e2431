"""``python -m sb3_vgcrl.train``: the command :mod:`sb3_vgcrl.zoo.train`, under the name its users type."""

import sys

from sb3_vgcrl.zoo.train import main

if __name__ == "__main__":
    sys.exit(main())
