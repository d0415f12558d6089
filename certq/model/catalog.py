"""Find models by name or by file: the bundled systems of ``certq.models`` and user files.

A bundled model is a module of the top-level ``models/`` folder, installed as the package
``certq.models``; its name is the module name (``mountain_car``; ``mountain-car`` also works).
A user model is a Python file that defines ``build(**options)`` returning a
:class:`certq.Model`, or a module-level ``model``. Files are read through
``importlib.resources``, so the catalog works from a source checkout and from an install alike.
"""

from __future__ import annotations

import ast
import difflib
import errno
import hashlib
import importlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import ModuleType

import numpy as np

from certq.model.model import Model

_PACKAGE = "certq.models"


def _bundled_files() -> dict[str, resources.abc.Traversable]:
    """Module name -> source file, for every public module of the bundled models package."""
    return {entry.name[:-3]: entry for entry in resources.files(_PACKAGE).iterdir()
            if entry.is_file() and entry.name.endswith(".py") and not entry.name.startswith("_")}


def list_models() -> list[tuple[str, str]]:
    """(name, one-line description) of every bundled model, sorted by name.

    The description is the first line of the module docstring, read without importing the
    module, so listing stays fast and does not run model code.
    """
    out = []
    for name, entry in sorted(_bundled_files().items()):
        doc = ast.get_docstring(ast.parse(entry.read_text(encoding="utf-8"))) or ""
        out.append((name, doc.splitlines()[0] if doc else ""))
    return out


def load_model(name_or_path: str | os.PathLike, **options: object) -> Model:
    """The model of a bundled name or of a Python file, built with ``options``.

    A path (an ``os.PathLike``, or a string ending in ``.py`` or holding a path separator) is
    loaded as a file; anything else is a bundled name (see :func:`list_models`).

    Raises:
        LookupError: no bundled model has that name (the message lists close matches and
            all names).
        FileNotFoundError: the file does not exist.
        ValueError: the file is not a ``.py`` file, or defines neither ``build`` nor ``model``.
        TypeError: ``build`` returns something other than a Model, ``model`` is not a Model,
            or options are given to a file that has only ``model``.
        Exceptions raised by the model's own code propagate unchanged, with a note naming
        the model.
    """
    return find_model(name_or_path).build(**options)


def find_model(name_or_path: str | os.PathLike) -> ModelSource:
    """The module of a bundled name or of a Python file (found as :func:`load_model` finds
    it), not built yet: its :attr:`ModelSource.defaults` can be read first."""
    if isinstance(name_or_path, os.PathLike) or _looks_like_path(name_or_path):
        path = Path(name_or_path).expanduser()
        return ModelSource(_load_file(path), str(path))
    module = _load_bundled(name_or_path)
    return ModelSource(module, f"the bundled model {module.__name__.rsplit('.', 1)[-1]!r}")


SETTINGS = ("cells", "input_values", "objective", "gamma")
"""The ``certify`` keywords a model's ``DEFAULTS`` may set, beside ``"options"``."""


@dataclass(frozen=True)
class ModelSource:
    """A model's module: what it builds, and the settings it recommends for certifying it.

    A module may define ``DEFAULTS``, a dict with ``"options"`` (keywords of its ``build``)
    and any of :data:`SETTINGS`: what ``certq certify NAME`` uses where neither the command
    line nor a config file says otherwise, chosen so that the defaults certify something in
    seconds (``certq models`` shows them). A module without it gets certq's general defaults.
    """

    module: ModuleType
    where: str

    def build(self, **options: object) -> Model:
        """The model built with ``options`` (see :func:`load_model` for the errors)."""
        return _model_of(self.module, self.where, options)

    @property
    def defaults(self) -> dict:
        """``DEFAULTS`` checked, as plain lists and numbers (JSON as it stands); {} if none."""
        raw = getattr(self.module, "DEFAULTS", {})
        if not isinstance(raw, dict):
            raise TypeError(f"{self.where}: DEFAULTS must be a dict, got {type(raw).__name__}")
        unknown = set(raw) - {"options", *SETTINGS}
        if unknown:
            raise ValueError(f"{self.where}: DEFAULTS has unknown keys {sorted(unknown)}; it "
                             f"may hold 'options' and {', '.join(SETTINGS)}")
        options = raw.get("options", {})
        if not isinstance(options, dict) or not all(isinstance(k, str) for k in options):
            raise TypeError(f"{self.where}: DEFAULTS['options'] must be a dict of build() "
                            f"keywords")
        return {key: _plain(value) for key, value in raw.items()}

    @property
    def options(self) -> dict:
        """The recommended keywords of ``build``."""
        return self.defaults.get("options", {})

    @property
    def settings(self) -> dict:
        """The recommended keywords of ``certq.certify``."""
        return {k: v for k, v in self.defaults.items() if k != "options"}


def _plain(value: object) -> object:
    """numpy arrays and scalars as lists and Python numbers, inside dicts and lists too."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


def _looks_like_path(text: object) -> bool:
    """A string names a file when it ends in .py or holds a path separator."""
    if not isinstance(text, str):
        raise TypeError(f"name_or_path must be a str or os.PathLike, got {type(text).__name__}")
    separators = {os.sep, "/"} | ({os.altsep} if os.altsep else set())
    return text.endswith(".py") or any(s in text for s in separators)


def _load_bundled(name: str) -> ModuleType:
    files = _bundled_files()
    key = name.replace("-", "_")
    if key not in files:
        close = difflib.get_close_matches(key, files, n=3)
        hint = f"did you mean {', '.join(close)}? " if close else ""
        raise LookupError(f"no bundled model named {name!r}; {hint}"
                          f"available: {', '.join(sorted(files))} "
                          f"(or give the path of a .py file)")
    return importlib.import_module(f"{_PACKAGE}.{key}")


def _load_file(path: Path) -> ModuleType:
    """Execute a model file as a fresh module, registered in sys.modules under a name made
    from its resolved path (loading the file again replaces it)."""
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, "no model file", str(path))
    if path.suffix != ".py":
        raise ValueError(f"a model file must be a Python file ending in .py, got {path}")
    resolved = path.resolve()
    digest = hashlib.sha1(str(resolved).encode()).hexdigest()[:12]
    module_name = f"certq_user_model_{digest}"
    spec = importlib.util.spec_from_file_location(module_name, resolved)
    assert spec is not None and spec.loader is not None  # always, for a .py file
    module = importlib.util.module_from_spec(spec)
    # Registered first, as the import system does, so that dataclasses and pickling of the
    # file's own classes find their module.
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException as err:
        sys.modules.pop(module_name, None)
        _note(err, f"while loading the model file {path}")
        raise
    return module


def _model_of(module: ModuleType, where: str, options: dict[str, object]) -> Model:
    build = getattr(module, "build", None)
    if build is not None:
        if not callable(build):
            raise TypeError(f"{where}: build must be a function, got {type(build).__name__}")
        try:
            model = build(**options)
        except Exception as err:
            _note(err, f"while building {where} with options {options!r}")
            raise
        if not isinstance(model, Model):
            raise TypeError(f"{where}: build() returned {type(model).__name__}, "
                            f"not a certq.Model")
        return model
    if not hasattr(module, "model"):
        raise ValueError(f"{where} defines neither build(**options) nor a module-level model")
    if not isinstance(module.model, Model):
        raise TypeError(f"{where}: model is a {type(module.model).__name__}, not a certq.Model")
    if options:
        raise TypeError(f"{where} defines a fixed model and no build(), so it takes no options "
                        f"(got {', '.join(options)})")
    return module.model


def _note(err: BaseException, text: str) -> None:
    """Attach context to an exception from model code without changing its type."""
    if hasattr(err, "add_note"):  # Python >= 3.11; older versions keep the plain traceback
        err.add_note(text)
