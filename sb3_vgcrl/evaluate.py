"""``python -m sb3_vgcrl.evaluate``: the command :mod:`sb3_vgcrl.zoo.evaluate`, under the name its users type."""

import sys

from sb3_vgcrl.zoo.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
