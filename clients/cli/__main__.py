"""``python -m clients.cli``: the same as the ``rigless`` console script."""

import sys

from clients.cli import main

sys.exit(main())
