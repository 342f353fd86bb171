"""Execution backends of every pool of the package: a local process pool or Ray tasks, and the
output directories the calling process writes results into.

Both backends run ``fn(task)`` for every task and hand each ``(task, result)`` to ``on_done`` in the
calling process as soon as it is ready (the caller stores results and shows progress there, so
workers, local or on a Ray cluster, never touch the output directory).  ``fn`` must be a
module-level function and tasks plain picklable values; results are then the same whatever the
backend, the number of workers or the order of completion, as long as ``fn`` is a pure function
of its task.  Each worker first loads the plugins the calling process loaded
(:mod:`consensus_env.plugins`), so the names they registered are known there too.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

from .plugins import PluginError, loaded_plugins, one_line, restore_plugins

__all__ = [
    "BACKENDS",
    "MAX_WORKERS",
    "RAY_LOCAL_CPUS",
    "check_options",
    "check_workers",
    "default_workers",
    "import_ray",
    "run_tasks",
    "run_cached",
    "check_output_dir",
    "prepare_output_dir",
    "check_output_file",
    "prepare_output_file",
    "remove_stale_temporaries",
]

BACKENDS = ("local", "ray")
#: Default (and suggested maximum) number of local worker processes.
MAX_WORKERS = 2
#: CPUs of the local Ray instance started when no ``address`` is given.
RAY_LOCAL_CPUS = 2


def default_workers(n_tasks: int) -> int:
    """``min(MAX_WORKERS, CPU count, n_tasks)``, at least 1."""
    return max(1, min(MAX_WORKERS, os.cpu_count() or 1, n_tasks))


def check_workers(workers):
    """``workers`` if it is None or a positive integer, else ValueError naming it."""
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ValueError(f"workers must be None or a positive integer, got {workers!r}")
    return workers


def check_options(backend, workers, address) -> None:
    """ValueError (naming the parameter) unless ``backend``, ``workers`` and ``address`` fit together."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    check_workers(workers)
    if address is not None:
        if backend != "ray":
            raise ValueError(f"address applies only to backend='ray', got address={address!r} with backend={backend!r}")
        if not isinstance(address, str) or not address:
            raise ValueError(
                f"address must be a non-empty string such as 'auto' or 'ray://host:10001', got {address!r}"
            )
    if workers is not None and backend == "ray":
        raise ValueError("workers applies only to backend='local' (Ray schedules by the CPUs of its cluster)")


def run_tasks(
    fn: Callable,
    tasks: Sequence,
    on_done: Callable,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> None:
    """Run ``fn(task)`` for each task on ``backend``; call ``on_done(task, result)`` for each.

    ``local``: a process pool of ``workers`` processes (default :func:`default_workers`;
    ``workers=1`` runs in this process, in order).  ``ray``: one Ray task per task, on the
    running Ray instance if there is one, else on ``ray.init(address=address)`` or, without an
    address, on a local instance with :data:`RAY_LOCAL_CPUS` CPUs that is shut down afterwards.
    An exception in a task is raised here (remaining tasks are cancelled)."""
    check_options(backend, workers, address)
    tasks = list(tasks)
    if not tasks:
        return
    if backend == "local":
        _run_local(fn, tasks, on_done, default_workers(len(tasks)) if workers is None else min(workers, len(tasks)))
    else:
        _run_ray(fn, tasks, on_done, address)


def _saved_task(task, data):
    """The default cache layout's reading: the result, if the file was made from ``task``."""
    return data["result"] if data.get("task") == task else None


def _task_and_result(task, result):
    return {"task": task, "result": result}


def run_cached(
    fn: Callable,
    tasks: Mapping[str, object],
    directory,
    *,
    pack: Callable = _task_and_result,
    unpack: Callable = _saved_task,
    send: Callable | None = None,
    json_kwargs: Mapping | None = None,
    on_done: Callable | None = None,
    progress: bool = False,
    desc: str = "tasks",
    unit: str = "task",
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
) -> tuple[dict, list[str]]:
    """Run ``fn`` over the ``tasks`` (name -> task) whose results are not cached in ``directory``,
    one JSON file ``<name>.json`` per task; returns ``(results, computed)``: every task's result
    by name, in the order of ``tasks``, and the names computed now, in the order they finished.

    A task is reused when its file reads as JSON and ``unpack(task, data)`` returns a result
    (not None: the file was made from this very task); otherwise ``fn(send(name, task))`` runs
    (``send`` default: the task itself; it may add what the worker needs but the file must not
    hold) on :func:`run_tasks`'s ``backend``, and as each result arrives, in this process, the
    file ``pack(task, result)`` is written atomically (``json.dumps(..., **json_kwargs)`` and a
    newline), then ``on_done(name, result)`` is called.  The default layout is
    ``{"task": task, "result": result}``, reused when the saved task equals the task.  An
    interrupted run therefore resumes where it stopped.  ``progress``: a tqdm bar on stderr
    (``desc``, ``unit``) counting the reused tasks as done."""
    from .files import atomic_write_text

    check_options(backend, workers, address)
    out = Path(directory)
    results: dict = {}
    for name, task in tasks.items():
        try:
            result = unpack(task, json.loads((out / f"{name}.json").read_text(encoding="utf-8")))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            result = None
        if result is not None:
            results[name] = result
    todo = [name for name in tasks if name not in results]
    sent = [(name, tasks[name] if send is None else send(name, tasks[name])) for name in todo]
    names: dict[int, list[str]] = {}
    for name, task in sent:
        names.setdefault(id(task), []).append(name)
    computed: list[str] = []
    out.mkdir(parents=True, exist_ok=True)
    from tqdm.auto import tqdm

    with tqdm(
        total=len(tasks), initial=len(results), desc=desc, unit=unit, disable=not progress, file=sys.stderr
    ) as bar:

        def arrived(task, result) -> None:
            name = names[id(task)].pop(0)
            text = json.dumps(pack(tasks[name], result), **(json_kwargs or {}))
            atomic_write_text(out / f"{name}.json", text + "\n")
            results[name] = result
            computed.append(name)
            if on_done is not None:
                on_done(name, result)
            bar.set_postfix_str(name)
            bar.update()

        run_tasks(fn, [task for _, task in sent], arrived, backend=backend, workers=workers, address=address)
    return {name: results[name] for name in tasks}, computed


#: In a worker of the local pool: why the calling process's plugins failed to load, or None.
#: An initializer that raises breaks the whole pool (``BrokenProcessPool``, with the cause lost
#: in the worker's stderr), so the failure is kept here and raised by each task instead.
_plugin_failure: str | None = None


def _restore_in_worker(state) -> None:
    global _plugin_failure
    try:
        restore_plugins(state)
    except BaseException as exc:  # SystemExit too: anything raised here would break the pool
        _plugin_failure = str(exc) if isinstance(exc, PluginError) else one_line(exc)


def _after_plugins(fn, task):
    """A local pool's task: ``fn(task)``, or the PluginError of the worker's failed plugins."""
    if _plugin_failure is not None:
        raise PluginError(f"a worker process could not load the plugins this process loaded: {_plugin_failure}")
    return fn(task)


def _run_local(fn, tasks, on_done, workers: int) -> None:
    if workers == 1:
        for task in tasks:
            on_done(task, fn(task))
        return
    # "spawn": fresh interpreters, the same on every platform, and safe next to tqdm's thread
    # each worker first loads the plugins this process loaded (consensus_env.plugins)
    state = loaded_plugins()
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=_restore_in_worker if state else None,
        initargs=(state,) if state else (),
    ) as pool:
        if state:
            pending = {pool.submit(_after_plugins, fn, task): task for task in tasks}
        else:
            pending = {pool.submit(fn, task): task for task in tasks}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    task = pending.pop(fut)
                    on_done(task, fut.result())
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def import_ray():
    """``import ray``, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            f"the ray backend needs Ray: pip install 'consensus_env[distributed]' (or use --backend local): {exc}"
        ) from exc
    return ray


def _with_plugins(state, fn, task):
    """A Ray task: ``fn(task)`` once the worker has loaded the plugins of ``state``."""
    restore_plugins(state)
    return fn(task)


def _run_ray(fn, tasks, on_done, address) -> None:
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if address is not None:
            ray.init(address=address)
        else:
            ray.init(num_cpus=RAY_LOCAL_CPUS, include_dashboard=False)
        started = True
    try:
        state = loaded_plugins()
        if state:  # each task first loads the plugins this process loaded (once per worker)
            remote = ray.remote(num_cpus=1)(_with_plugins)
            refs = {remote.remote(state, fn, task): task for task in tasks}
        else:
            remote = ray.remote(num_cpus=1)(fn)
            refs = {remote.remote(task): task for task in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    on_done(refs[ref], ray.get(ref))
        except BaseException:
            for ref in pending:
                ray.cancel(ref)
            raise
    finally:
        if started:
            ray.shutdown()


# --- output directories -------------------------------------------------------------------------------
# Results are written atomically (consensus_env.files: a hidden temporary ``.<name>.<random>.tmp``
# beside the target, then a rename).  A killed run leaves such temporaries behind; every writer
# removes them from its output directory when it starts.


def _check_ancestors(p: Path, name: str) -> None:
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{name}={os.fspath(p)!r} lies under {os.fspath(parent)!r}, which is a file")
            return


def check_output_dir(path, name: str = "out_dir") -> Path:
    """``path`` as a Path if it can be an output directory (it is one, or does not exist yet and
    no existing ancestor is a file); ValueError naming ``name`` otherwise.  Writes nothing."""
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise ValueError(f"{name} must be a directory path, got {path!r}")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{name}={os.fspath(p)!r} is an existing file, not a directory")
    _check_ancestors(p, name)
    return p


def remove_stale_temporaries(directory, target: str | None = None) -> list[Path]:
    """Delete the atomic writers' temporaries in ``directory``: every ``.*.tmp`` file, or only
    those of the file named ``target`` (``.<target>.*.tmp``).  Returns the paths removed."""
    d = Path(directory)
    removed = []
    for stale in d.glob(f".{target}.*.tmp" if target is not None else ".*.tmp"):
        if stale.is_file():
            stale.unlink(missing_ok=True)
            removed.append(stale)
    return removed


def prepare_output_dir(path, name: str = "out_dir") -> Path:
    """Check ``path`` (:func:`check_output_dir`), create it and remove the temporaries a killed
    run left in it."""
    p = check_output_dir(path, name)
    p.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(p)
    return p


def check_output_file(path, name: str = "out") -> Path:
    """``path`` as a Path if a file can be written there (not an existing directory, no existing
    ancestor a file); ValueError naming ``name`` otherwise.  Writes nothing."""
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise ValueError(f"{name} must be a file path, got {path!r}")
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{name}={os.fspath(p)!r} is an existing directory, not a file")
    _check_ancestors(p, name)
    return p


def prepare_output_file(path, name: str = "out") -> Path:
    """Check ``path`` (:func:`check_output_file`), create its directory and remove the
    temporaries a killed run left for this file (only ``.<file name>.*.tmp``: the directory may
    be shared)."""
    p = check_output_file(path, name)
    p.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(p.parent, p.name)
    return p
