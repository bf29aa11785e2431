"""``python -m sb3_vgcrl.plot``: the command :mod:`sb3_vgcrl.zoo.plot`, under the name its users type."""

import sys

from sb3_vgcrl.zoo.plot import main

if __name__ == "__main__":
    sys.exit(main())
