"""``python -m sb3_vgcrl.enjoy``: the command :mod:`sb3_vgcrl.zoo.enjoy`, under the name its users type."""

import sys

from sb3_vgcrl.zoo.enjoy import main

if __name__ == "__main__":
    sys.exit(main())
