"""certq.models from the models/ folder of the copy in CERTQ_MUTANT_COPY.

tests/mutants/run.py puts this folder on the path of each copy it runs the tests in: an
editable install of certq maps certq.models to the repository's models/ folder, so without
this a copy would import the repository's models, edits in progress included.
"""

import importlib.util
import os
import sys


class CopyModels:
    """A finder of ``certq.models`` alone, ahead of the others."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name != "certq.models":
            return None
        folder = os.path.join(os.environ["CERTQ_MUTANT_COPY"], "models")
        return importlib.util.spec_from_file_location(
            name, os.path.join(folder, "__init__.py"), submodule_search_locations=[folder])


if os.environ.get("CERTQ_MUTANT_COPY"):
    sys.meta_path.insert(0, CopyModels)
