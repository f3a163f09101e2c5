"""``python -m sqgrasp`` is the ``sqgrasp`` command."""

import sys

from .cli import main

sys.exit(main())
