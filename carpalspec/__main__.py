"""``python -m carpalspec``: the command line."""

import sys

from .cli.app import main

sys.exit(main())
