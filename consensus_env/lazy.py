"""Names of a package imported on first use (PEP 562), for the package's ``__init__``."""

from __future__ import annotations

import importlib

#: ``typing.TYPE_CHECKING`` without importing typing (several ms of ``import consensus_env``, so of
#: ``consensus-env --help``); type checkers take any ``TYPE_CHECKING`` to be true.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping
    from typing import Any


def lazy_names(package: str, namespace: dict, homes: Mapping[str, str], public: Iterable[str]):
    """``(__getattr__, __dir__)`` for the package ``package`` whose globals are ``namespace``:
    a name of ``homes`` (name -> submodule) is imported from that submodule, any other name as a
    submodule of ``package`` (``ce.network``), on first use, and then kept in ``namespace``; an
    unknown name is an AttributeError.  ``__dir__`` lists ``public`` too."""
    public = tuple(public)

    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        home = homes.get(name)
        if home is not None:
            value = getattr(importlib.import_module(f"{package}.{home}"), name)
        else:
            try:
                value = importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as exc:
                if exc.name != f"{package}.{name}":
                    raise
                raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(public))

    getattr_: Callable[[str], Any] = __getattr__
    return getattr_, __dir__
