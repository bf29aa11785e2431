"""``python -m sb3_vgcrl.table``: the command :mod:`sb3_vgcrl.experiments.table`, under the name its users type."""

import sys

from sb3_vgcrl.experiments.table import main

if __name__ == "__main__":
    sys.exit(main())
