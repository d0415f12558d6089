"""Stage 9, backends: where else a build or a solve may run. Each registers itself with
certq._executors by name and is imported on first use, so an optional library (dask) is needed
only by those who ask for it.

Uses: the core stages, through the interfaces they already offer.
"""

import importlib

from certq._executors import register

register("dask", lambda: importlib.import_module("certq.backends.dask"))
