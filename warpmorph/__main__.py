"""``python -m warpmorph``: the same as the ``warpmorph`` command."""

import sys

from .cli.main import main

sys.exit(main())
