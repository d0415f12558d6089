"""``python -m certq``: the command line."""

import sys

from certq.ui.cli import main

sys.exit(main())
