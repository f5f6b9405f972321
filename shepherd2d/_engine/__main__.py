"""``python -m shepherd2d._engine --check``: see :mod:`.layout_check`."""

import sys

from .layout_check import main

sys.exit(main())
