"""Plugins: modules that register extensions (controllers, plants, link models, network presets,
reward terms, operators), loaded by the ``consensus-env`` program and by every worker process of
its pools.

Two ways to give one:

- **installed**: an entry point of the group ``consensus_env.plugins`` (:data:`GROUP`) in the
  metadata of an installed distribution.  Its value is a module (``"my_pkg.extensions"``:
  importing it registers) or a callable (``"my_pkg.extensions:register"``: called with no
  arguments).  :func:`load_plugins` loads them all, in the order of their names;
  ``consensus-env`` does so when a subcommand is chosen (``consensus-env --help`` loads none).
- **given**: ``consensus-env --plugin MODULE`` or ``--plugin FILE.py`` (repeatable, before the
  subcommand), :func:`load_plugin` in Python: a module importable from ``sys.path`` (or, failing
  that, from the current directory) or a Python file, imported under its stem.

Each plugin is loaded once per process: a second load of the same entry point, module or file
does nothing.  A plugin that fails to load raises :class:`PluginError` (a ValueError) naming it
and its exception; ``consensus-env`` turns it into a one-line usage error (exit status 2).

The pools of :mod:`consensus_env.backends` (the local spawn pool and Ray tasks) start fresh
interpreters: each worker loads what the calling process loaded (:func:`loaded_plugins`,
:func:`restore_plugins`) before its first task, so a name a plugin registered is known there.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["GROUP", "PluginError", "PluginState", "load_plugins", "load_plugin", "loaded_plugins", "restore_plugins"]

#: The entry-point group of installed plugins.
GROUP = "consensus_env.plugins"


class PluginError(ValueError):
    """A plugin could not be loaded: the message names it and the exception it raised (one line)."""


@dataclass(frozen=True)
class PluginState:
    """What a process loaded, as a worker process repeats it: whether the installed entry points
    were loaded, the given plugins (module names and absolute file paths) in order, and the
    directories added to ``sys.path`` to find them."""

    installed: bool = False
    given: tuple[str, ...] = ()
    path: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return self.installed or bool(self.given)


_installed_done = False
#: The installed entry points loaded, as "name = value".
_entry_points: dict[str, None] = {}
#: The given plugins loaded, as the worker processes load them, and the sys.path entries added.
_given: dict[str, None] = {}
_path: dict[str, None] = {}


def one_line(exc: BaseException) -> str:
    """``"Type: message"`` on one line (the message's own line breaks and runs of spaces folded)."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def load_plugins() -> tuple[str, ...]:
    """Load every installed entry point of :data:`GROUP` not loaded yet (sorted by name); return
    their ``"name = value"``.  The discovery reads the installed distributions' metadata once per
    process; later calls return ``()`` at once."""
    global _installed_done
    if _installed_done:
        return ()
    from importlib.metadata import entry_points

    loaded = []
    for ep in sorted(entry_points(group=GROUP), key=lambda ep: (ep.name, ep.value)):
        key = f"{ep.name} = {ep.value}"
        if key in _entry_points:
            continue
        dist = getattr(getattr(ep, "dist", None), "name", None)
        where = f"plugin entry point {key!r} (group {GROUP!r}{f', distribution {dist!r}' if dist else ''})"
        try:
            obj = ep.load()
        except Exception as exc:
            raise PluginError(f"{where} failed to load: {one_line(exc)}") from exc
        if not isinstance(obj, type(sys)):
            if not callable(obj):
                raise PluginError(f"{where} is neither a module nor a callable: {obj!r}")
            try:
                obj()
            except Exception as exc:
                raise PluginError(f"{where} failed: {one_line(exc)}") from exc
        _entry_points[key] = None
        loaded.append(key)
    _installed_done = True
    return tuple(loaded)


def _is_file(spec: str) -> bool:
    return spec.endswith(".py") or os.sep in spec or (os.altsep is not None and os.altsep in spec)


def load_plugin(spec) -> str:
    """Load the plugin ``spec`` (a module name, or the path of a ``.py`` file) unless this process
    loaded it already; return the name it is loaded under (workers load that).  PluginError
    (naming ``spec``) if it cannot be found or raises while imported."""
    if not isinstance(spec, (str, os.PathLike)) or not os.fspath(spec).strip():
        raise PluginError(f"plugin must be a module name or a FILE.py path, got {spec!r}")
    spec = os.fspath(spec).strip()
    key = _load_file(spec) if _is_file(spec) else _load_module(spec)
    _given[key] = None
    return key


def _load_module(name: str) -> str:
    if not all(part.isidentifier() for part in name.split(".")):
        raise PluginError(f"plugin={name!r} is neither a module name nor a FILE.py path")
    if name in sys.modules:
        return name
    try:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            # the plugin itself (not one of its imports) is not on sys.path: look in the current directory
            cwd = os.getcwd()
            if exc.name is None or not (name == exc.name or name.startswith(exc.name + ".")) or cwd in sys.path:
                raise
            sys.path.append(cwd)
            try:
                importlib.import_module(name)
            except BaseException:
                sys.path.remove(cwd)
                raise
            _path[cwd] = None
    except Exception as exc:
        sys.modules.pop(name, None)
        raise PluginError(f"plugin {name!r} failed to load: {one_line(exc)}") from exc
    return name


def _load_file(spec: str) -> str:
    path = Path(spec).expanduser().resolve()
    if not path.is_file() or path.suffix != ".py":
        raise PluginError(f"plugin={spec!r} is not a Python file (FILE.py)")
    name = path.stem
    if not name.isidentifier():
        raise PluginError(f"plugin={spec!r}: the file's stem {name!r} is not a module name")
    key = str(path)
    present = sys.modules.get(name)
    if present is not None:
        if getattr(present, "__file__", None) and Path(present.__file__).resolve() == path:
            return key
        raise PluginError(f"plugin={spec!r}: a module named {name!r} is already imported (from {present!r})")
    module_spec = importlib.util.spec_from_file_location(name, path)
    if module_spec is None or module_spec.loader is None:  # pragma: no cover (a .py file always has one)
        raise PluginError(f"plugin={spec!r}: Python cannot import this file")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # dataclasses and pickle look the module up by its name
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:
        sys.modules.pop(name, None)
        raise PluginError(f"plugin {spec!r} failed to load: {one_line(exc)}") from exc
    return key


def loaded_plugins() -> PluginState:
    """What this process loaded (for :func:`restore_plugins` in a worker process)."""
    return PluginState(_installed_done, tuple(_given), tuple(_path))


def restore_plugins(state: PluginState) -> None:
    """Load, in a worker process, what :func:`loaded_plugins` returned in the calling process
    (each plugin once: a worker that runs several tasks loads them the first time)."""
    for entry in state.path:
        if entry not in sys.path:
            sys.path.append(entry)
    if state.installed:
        load_plugins()
    for spec in state.given:
        load_plugin(spec)
