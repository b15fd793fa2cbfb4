"""``python -m sved``: the ``sved-client`` command."""

import sys

from .cli import main

sys.exit(main())
