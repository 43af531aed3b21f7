"""``python -m engage.report {all | run NOTEBOOK | index} [--smoke 0|1]``: ``make report``."""

import sys

from engage.report.runner import main

sys.exit(main())
