"""``python -m walker_analysis.stability.cli``: the same as ``walker-stability``."""

import sys

from . import main

sys.exit(main())
