"""``python -m engage.cli ...``: the ``engage`` command, run as a module."""

import sys

from engage.cli.main import main

sys.exit(main())
