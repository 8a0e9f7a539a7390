"""One function over many inputs on local worker processes or on a Ray cluster.

``run_tasks(fn, jobs, workers, engine)`` calls ``fn(*args)`` for every ``args`` of ``jobs`` and
yields the results as they complete: ``engine="local"`` in this process (``workers <= 1``) or in
``workers`` spawned processes, ``engine="ray"`` as one Ray task per input (Ray's own scheduling
over the cluster it connects to: ``RAY_ADDRESS``, else a local Ray instance).  ``fn`` must be a
module-level function and its inputs and results picklable; what it writes to disk must go to a
folder every worker sees (a shared file system on a cluster).

Ray is not a dependency of the package: ``resolve_engine("auto")`` picks it where it can be
imported and says so otherwise (then local workers run), so a laptop and a cluster run the same
command.
"""
from __future__ import annotations

import importlib
import importlib.util
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Iterator, Optional, Sequence, Tuple

ENGINES = ("local", "ray")
RAY_CHOICES = ("off", "auto", "on")  # the --ray flag: never, where installed, required
RAY_MISSING = ("Ray is not installed (pip install 'ray>=2'): the recordings run on local worker processes "
               "(--workers)")


class RayUnavailable(RuntimeError):
    """``--ray on`` where the ``ray`` package cannot be imported."""


def ray_installed() -> bool:
    """Whether the optional ``ray`` package can be imported here."""
    return importlib.util.find_spec("ray") is not None


def resolve_engine(ray: str, log: Optional[Callable[[str], None]] = None, installed: Optional[bool] = None) -> str:
    """The engine a ``--ray`` choice of ``RAY_CHOICES`` runs on: ``off`` -> local; ``auto`` -> ray
    where installed, else local (``log`` gets ``RAY_MISSING``); ``on`` -> ray, or
    ``RayUnavailable``.  ``installed``: whether Ray can be imported (default: ``ray_installed()``)."""
    if ray not in RAY_CHOICES:
        raise ValueError(f"--ray must be one of {RAY_CHOICES}, got {ray!r}")
    if ray == "off":
        return "local"
    have = ray_installed() if installed is None else installed
    if have:
        return "ray"
    if ray == "on":
        raise RayUnavailable(RAY_MISSING.split(":")[0] + ": install it, or use --ray auto / off")
    if log is not None:
        log(RAY_MISSING)
    return "local"


def run_tasks(fn: Callable[..., Any], jobs: Sequence[Tuple], workers: int = 1, engine: str = "local") -> Iterator[Any]:
    """``fn(*args)`` for every ``args`` of ``jobs``, yielded in the order they complete (module
    docstring); an exception in a task is raised here."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if not jobs:
        return
    if engine == "ray":
        yield from _ray_tasks(fn, jobs)
    elif workers <= 1:
        for args in jobs:
            yield fn(*args)
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
            futs = [ex.submit(fn, *args) for args in jobs]
            for fut in as_completed(futs):
                yield fut.result()


def _ray_tasks(fn: Callable[..., Any], jobs: Sequence[Tuple]) -> Iterator[Any]:
    ray = importlib.import_module("ray")  # the optional engine (module docstring)
    if not ray.is_initialized():
        ray.init(ignore_reinit_error=True, log_to_driver=False)
    task = ray.remote(fn)
    pending = [task.remote(*args) for args in jobs]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])
