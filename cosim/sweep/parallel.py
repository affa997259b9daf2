"""Running many closed loops: per-process FMU reuse, a local process pool, a Dask cluster.

    rows = map_runs(fn, items, workers=2)                      # local processes (default: cores)
    rows = map_runs(fn, items, dask="tcp://scheduler:8786",    # a dask.distributed cluster
                    fmu_files=[".../PneumaticActuator.fmu", ...])

`fn(item)` runs in the worker processes (it must be importable there: a module-level function
of an installed package) and the results come back in the order of `items`.

Reuse. Every process (every thread of it) keeps a small cache of opened CoSimulation
instance sets (`instance_set`, keyed by the FMU files and the wiring): the first run of a
worker loads the FMUs, every later run with the same FMUs resets them with fmi2Reset and runs
again (CoSimulation.rerun), which
gives the same trajectories, bit for bit, as freshly loaded FMUs. The cache is closed at the
exit of the process (and when a Dask worker drops the FMU plugin).

FMUs on a cluster. Dask workers need the cosim package (the same environment) but not the
FMU files: `map_runs(..., dask=ADDRESS, fmu_files=paths)` registers a worker plugin that holds
the bytes of the .fmu files and writes them into a temporary folder on every worker, present
and future, once per worker; `local_fmu(path)` then maps the client's path to that copy (on
the client, and in the local pool, it returns the path unchanged). The FMU binaries must suit
the workers' platform (they are built for the machine that ran `cosim build`).
"""
from __future__ import annotations

import concurrent.futures as cf
import hashlib
import math
import multiprocessing
import multiprocessing.util
import os
import signal
import shutil
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Callable, Iterable, Sequence

from l1_pneumatic_cosim.errors import CosimError

#: instance sets kept per process and thread (a sweep uses one or two: plant + L1, plant + PID)
MAX_SETS = 4

# --- per-process reuse of loaded FMUs ------------------------------------------------------------
#
# The sets are per thread too: a Dask worker with several threads runs several loops at once,
# and one instance set must not be stepped by two of them.

_SETS: "dict[int, OrderedDict[tuple, object]]" = {}
_LOCK = threading.Lock()


def file_key(path: str | os.PathLike) -> tuple:
    """Identifies an FMU file's version: its path, size and modification time."""
    p = Path(path)
    st = p.stat()
    return (str(p.resolve()), st.st_size, st.st_mtime_ns)


def _mine() -> "OrderedDict[tuple, object]":
    with _LOCK:
        return _SETS.setdefault(threading.get_ident(), OrderedDict())


def instance_set(key: tuple, factory: Callable[[], object]):
    """The opened CoSimulation kept under `key` in this process and thread, made by factory()
    (and opened) on first use. The least recently used set beyond MAX_SETS is closed."""
    sets = _mine()
    sim = sets.get(key)
    if sim is None:
        _close_at_exit()
        sim = factory()
        sim.open()
        sets[key] = sim
        while len(sets) > MAX_SETS:
            _, old = sets.popitem(last=False)
            old.close()
    else:
        sets.move_to_end(key)
    return sim


def discard(key: tuple) -> None:
    """Closes and forgets this thread's set under `key` (after a run that failed: the next one
    reloads)."""
    sim = _mine().pop(key, None)
    if sim is not None:
        sim.close()


def clear_cache() -> None:
    """Closes every kept instance set of this process (all threads: call it when no run is
    under way)."""
    with _LOCK:
        sets = [sim for per_thread in _SETS.values() for sim in per_thread.values()]
        _SETS.clear()
    for sim in sets:
        try:
            sim.close()
        except Exception:  # noqa: BLE001 - at exit, best effort
            pass


def cached_sets() -> int:
    with _LOCK:
        return sum(len(per_thread) for per_thread in _SETS.values())


_finalizer_pid: int | None = None


def _close_at_exit() -> None:
    """clear_cache at the exit of this process: a multiprocessing finalizer runs in the main
    process (atexit) and in pool children (which drop the finalizers inherited from their
    parent, hence the registration per process id)."""
    global _finalizer_pid
    if _finalizer_pid != os.getpid():
        multiprocessing.util.Finalize(None, clear_cache, exitpriority=10)
        _finalizer_pid = os.getpid()


# --- FMU files shipped to Dask workers -----------------------------------------------------------

_UPLOADED: dict[str, Path] = {}   # client path -> this worker's copy


def local_fmu(path: str | os.PathLike) -> Path:
    """This process's copy of the FMU the client knows as `path` (the path itself unless an
    FMUUpload plugin installed a copy here)."""
    if str(path) in _UPLOADED:
        return _UPLOADED[str(path)]
    return _UPLOADED.get(str(Path(path).resolve()), Path(path))


def uploaded_fmus() -> dict[str, str]:
    """The FMU copies installed in this process by FMUUpload: client path -> local path."""
    return {src: str(dst) for src, dst in _UPLOADED.items()}


def _digest(blobs: dict[str, bytes]) -> str:
    h = hashlib.sha256()
    for name in sorted(blobs):
        h.update(name.encode())
        h.update(hashlib.sha256(blobs[name]).digest())
    return h.hexdigest()[:16]


def _worker_plugin_base():
    try:
        from distributed import WorkerPlugin
    except ImportError:  # pragma: no cover - only used with dask installed
        return object
    return WorkerPlugin


class FMUUpload(_worker_plugin_base()):
    """A dask worker plugin carrying FMU files: setup() writes them on the worker (once per
    worker process) and registers them for local_fmu(); teardown() closes the worker's kept
    instance sets and deletes the copies."""

    idempotent = True

    def __init__(self, blobs: dict[str, bytes]):
        self.blobs = dict(blobs)
        self.name = f"cosim-fmus-{_digest(self.blobs)}"
        self.folder: str | None = None

    @classmethod
    def from_files(cls, paths: Iterable[str | os.PathLike]) -> "FMUUpload":
        return cls({str(Path(p).resolve()): Path(p).read_bytes() for p in paths})

    def setup(self, worker=None):
        self.folder = tempfile.mkdtemp(prefix="cosim-fmus-")
        for i, (src, data) in enumerate(sorted(self.blobs.items())):
            sha = hashlib.sha256(data).hexdigest()[:12]
            dst = Path(self.folder) / f"{i}-{sha}" / Path(src).name
            dst.parent.mkdir()
            dst.write_bytes(data)
            _UPLOADED[src] = dst

    def teardown(self, worker=None):
        clear_cache()
        for src in self.blobs:
            _UPLOADED.pop(src, None)
        if self.folder:
            shutil.rmtree(self.folder, ignore_errors=True)


# --- executing a list of runs --------------------------------------------------------------------

def _run_chunk(fn: Callable, chunk: Sequence) -> list:
    return [fn(x) for x in chunk]


def _leave_ctrl_c_to_the_parent() -> None:
    """A pool worker's initializer: Ctrl-C (SIGINT to the whole process group) is the parent's
    to handle (a worker interrupted between two chunks would print a traceback of its own); the
    parent cancels the chunks not started and the pool ends with the ones running."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _chunks(items: list, parts: int, chunksize: int | None) -> list[tuple[int, list]]:
    n = len(items)
    size = chunksize or max(1, min(8, math.ceil(n / (4 * max(1, parts)))))
    return [(i, items[i:i + size]) for i in range(0, n, size)]


START_METHOD_ENV = "COSIM_START_METHOD"


def _main_is_rerunnable() -> bool:
    """Whether forkserver / spawn children can re-import __main__ (not so for `python - < file`)."""
    import sys
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    return path is None or os.path.isfile(path)


def _pool_context():
    """The start method of the pool's processes ($COSIM_START_METHOD overrides): forkserver with
    the sweep preloaded (children start fast and inherit neither the parent's threads nor its
    loaded FMUs); fork when __main__ cannot be re-imported (a script read from stdin); spawn
    where neither exists. As always with multiprocessing, a script that starts a pool needs
    the `if __name__ == "__main__":` guard."""
    methods = multiprocessing.get_all_start_methods()
    method = os.environ.get(START_METHOD_ENV)
    if method and method not in methods:
        raise ValueError(f"${START_METHOD_ENV} = {method!r}: choose from {', '.join(methods)}")
    if not method:
        if "forkserver" in methods and _main_is_rerunnable():
            method = "forkserver"
        elif "fork" in methods:
            method = "fork"
        else:
            method = "spawn"
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(["l1_pneumatic_cosim.sweep"])
    return ctx


def _forget_inherited() -> None:
    """In a forked child: the parent's instance sets are the parent's (closing them would delete
    its files); the child loads its own."""
    global _finalizer_pid, _LOCK
    _LOCK = threading.Lock()      # another thread may have held it at the fork
    _SETS.clear()
    _finalizer_pid = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_inherited)


class _Bar:
    def __init__(self, total: int, progress: bool, desc: str):
        self.bar = None
        if progress:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=desc, unit="run", dynamic_ncols=True,
                             disable=None)   # no bar where stderr is no terminal (a log file, CI)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: the default of map_runs's dask_timeout: how long a Dask cluster may have no worker (s)
DASK_TIMEOUT = 60.0


class ClusterLost(CosimError):
    """The Dask cluster had no worker (or no scheduler) for longer than the timeout."""


def map_runs(fn: Callable, items: Iterable, *, workers: int | None = None, dask=None,
             fmu_files: Iterable[str | os.PathLike] = (), progress: bool = False, desc: str = "runs",
             chunksize: int | None = None, on_result: Callable[[int, object], None] | None = None,
             dask_timeout: float = DASK_TIMEOUT) -> list:
    """[fn(x) for x in items], computed

    - in this process when workers <= 1 (or there is a single item),
    - on a local pool of `workers` processes (default: the cores available),
    - on a Dask cluster when `dask` is given: a scheduler address ("tcp://host:8786"), or a
      distributed.Client; `fmu_files` are then uploaded to the workers (see the module doc).
      A worker lost mid-run has its runs recomputed on the others (each result is taken
      once); a cluster left without any worker for `dask_timeout` seconds is a ClusterLost.

    Items go out in chunks (`chunksize`, default: about 4 chunks per worker, at most 8 items);
    `progress` shows a tqdm bar of the finished items; on_result(i, fn(items[i])) is called in
    this process as each result arrives (once per item), e.g. to write it to disk."""
    items = list(items)
    report = _once(on_result)
    if dask is not None:
        return _map_dask(fn, items, dask, list(fmu_files), progress, desc, chunksize, report, dask_timeout)
    workers = default_workers() if workers is None else max(1, int(workers))
    bar = _Bar(len(items), progress, desc)
    try:
        if workers == 1 or len(items) <= 1:
            out = []
            for i, x in enumerate(items):
                out.append(fn(x))
                report(i, out[-1])
                bar.update(1)
            return out
        chunks = _chunks(items, workers, chunksize)
        results: list = [None] * len(items)
        with cf.ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=_pool_context(),
                                    initializer=_leave_ctrl_c_to_the_parent) as pool:
            futures = {pool.submit(_run_chunk, fn, chunk): (start, len(chunk)) for start, chunk in chunks}
            try:
                for fut in cf.as_completed(futures):
                    start, n = futures[fut]
                    results[start:start + n] = fut.result()
                    for i in range(start, start + n):
                        report(i, results[i])
                    bar.update(n)
            except BaseException:   # Ctrl-C included: the chunks running (8 runs at most) end, the rest never start
                for fut in futures:
                    fut.cancel()
                raise
        return results
    finally:
        bar.close()


def local_cluster_size(address: str) -> int | None:
    """"local" or "local:N": a LocalCluster started here (N workers, default: the cores)."""
    if address == "local":
        return default_workers()
    if address.startswith("local:"):
        try:
            n = int(address[6:])
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"bad --dask {address!r}: expected local:N with N >= 1 workers")
        return n
    return None


def _once(on_result):
    """on_result, called at most once per item index."""
    seen: set[int] = set()

    def report(i, value):
        if on_result is not None and i not in seen:
            seen.add(i)
            on_result(i, value)
    return report


def _map_dask(fn, items, dask, fmu_files, progress, desc, chunksize, report, timeout) -> list:
    try:
        import distributed
    except ImportError as e:
        raise RuntimeError("--dask needs dask.distributed: pip install 'dask[distributed]'") from e
    cluster = client = None
    own_client = not isinstance(dask, distributed.Client)
    try:
        if own_client:
            n_local = local_cluster_size(str(dask))
            if n_local is not None:
                cluster = distributed.LocalCluster(n_workers=n_local, threads_per_worker=1, processes=True,
                                                   dashboard_address=None)
                client = distributed.Client(cluster, set_as_default=False)
            else:
                client = distributed.Client(str(dask), timeout=f"{min(timeout, 30.0):g}s", set_as_default=False)
        else:
            client = dask
        with client.as_current():
            return _run_on(client, distributed, fn, items, fmu_files, progress, desc, chunksize, report, timeout)
    finally:
        if own_client and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


#: how often the client looks at the cluster while it waits for results (s)
POLL = 0.5


def _worker_count(client) -> int | None:
    """The scheduler's workers now (None: the scheduler does not answer)."""
    try:
        return len(client.scheduler_info(n_workers=-1).get("workers", {}))
    except TypeError:            # distributed without the n_workers argument
        return len(client.scheduler_info().get("workers", {}))
    except Exception:  # noqa: BLE001 - a lost scheduler raises whatever the comm layer raises
        return None


def _run_on(client, distributed, fn, items, fmu_files, progress, desc, chunksize, report, timeout) -> list:
    """The chunks of `items` on the cluster of `client`, the FMU plugin registered meanwhile.
    The client waits in steps of POLL seconds and counts the workers at each: no worker (or no
    answer from the scheduler) for `timeout` seconds in a row ends the wait with ClusterLost.
    Dask itself resubmits the tasks of a worker that died to the others."""
    import time
    plugin = FMUUpload.from_files(fmu_files) if fmu_files else None
    if plugin is not None:
        client.register_plugin(plugin, name=plugin.name)
    n_workers = max(1, _worker_count(client) or 0)
    chunks = _chunks(items, n_workers, chunksize)
    bar = _Bar(len(items), progress, desc)
    results: list = [None] * len(items)
    futures = []
    try:
        futures = [client.submit(_run_chunk, fn, chunk, pure=False) for _, chunk in chunks]
        where = {f.key: (start, len(chunk)) for f, (start, chunk) in zip(futures, chunks)}
        pending, done_runs, alone_since = set(futures), 0, None
        while pending:
            try:
                done, pending = distributed.wait(pending, timeout=POLL, return_when="FIRST_COMPLETED")
            except distributed.TimeoutError:
                done = set()
            for fut in done:
                start, n = where[fut.key]
                results[start:start + n] = fut.result()
                for i in range(start, start + n):
                    report(i, results[i])
                done_runs += n
                bar.update(n)
            if not pending or done:
                alone_since = None
                continue
            if _worker_count(client):
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since >= timeout:
                raise ClusterLost(f"the Dask cluster has had no worker for {timeout:g} s "
                                  f"({done_runs} of {len(items)} runs finished)")
    finally:
        bar.close()
        for fut in futures:
            fut.cancel()
        if plugin is not None:
            try:
                client.unregister_worker_plugin(plugin.name)
            except Exception:  # noqa: BLE001 - best effort on a shared cluster
                pass
    return results
