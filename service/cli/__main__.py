"""``python -m service.cli``: the ``lowobs`` command."""

import sys

from service.cli import main

sys.exit(main())
