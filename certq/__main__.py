"""``python -m certq``: the command line."""

import sys

from certq.cli import main

sys.exit(main())
