"""``python -m warpdem ...`` is the same as the ``warpdem`` command."""

import sys

from warpdem.cli import main

sys.exit(main())
