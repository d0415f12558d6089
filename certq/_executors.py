"""Where a build or a solve runs: in this process, or on an executor that a backend registers.

The core stages know backends only by name through this registry, so that no core module
imports dask (or any other optional library) or the package that wraps it: ``certq.backends``
registers each backend when certq is imported, as a loader that imports the backend's module on
first use. ``"numpy"`` is this process and has no executor.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

LOCAL = "numpy"


class Executor(Protocol):
    """What a backend provides: a check of its client, a chunked build and a block solve.

    ``build(builder, terminal, limit, client, progress)`` returns the relation of all rows as
    :meth:`certq.abstraction.build.Builder.rows` does; ``solve(abst, gamma, **options)`` returns
    the Solution that :func:`certq.solve` would, with the same guarantees.
    """

    def check_client(self, client: object) -> None: ...

    def build(self, builder: Any, terminal: Any, limit: int, client: object,
              progress: Any) -> Any: ...

    def solve(self, abst: Any, gamma: float, **options: Any) -> Any: ...


_LOADERS: dict[str, Callable[[], Executor]] = {}


def register(name: str, loader: Callable[[], Executor]) -> None:
    """Make ``backend=name`` available; ``loader()`` imports and returns the executor."""
    _LOADERS[name] = loader


def names() -> tuple[str, ...]:
    return (LOCAL, *_LOADERS)


def executor(backend: object, client: object) -> Executor | None:
    """The executor of ``backend`` with its client checked, or None for this process (where a
    client is refused: it would be ignored)."""
    if backend == LOCAL:
        if client is not None:
            raise ValueError(f"client= is only used by backend={', '.join(map(repr, _LOADERS))}")
        return None
    if backend not in _LOADERS:
        raise ValueError(f"backend must be one of {', '.join(names())}, got {backend!r}")
    found = _LOADERS[backend]()
    found.check_client(client)
    return found
