"""``python -m sb3_vgcrl.experts``."""

import sys

from sb3_vgcrl.experts.cli import main

if __name__ == "__main__":
    sys.exit(main())
