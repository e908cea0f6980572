"""A resumable parameter scan on dask.distributed: one JSON file per finished task.

:func:`run_scan` maps a function over task mappings on a Dask cluster and writes each result as
soon as it arrives (``dask.distributed.as_completed``) to ``out_dir/tasks/<key>.json``, atomically
(a temporary file in the same folder, then ``os.replace``). A rerun skips every key that already
has a result file, so a killed scan resumes without redoing or losing finished tasks.

Task and result values must be JSON-representable: numbers, strings, booleans, None, lists and
mappings of them (numpy scalars and arrays are converted). JSON has no NaN or infinity, so
non-finite floats are stored as ``null`` and come back as NaN (None in non-numeric columns).

The function runs in worker processes: it must be picklable (a module-level function of an
importable module; cloudpickle sends functions of ``__main__`` by value) and it receives the task
as a plain ``dict``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import sys
import time
import traceback
import uuid
from collections.abc import Callable, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fneopt.errors import FneoptError, ModelError
from fneopt.io.files import write_atomic

#: the ``format`` field of every task file
TASK_FORMAT = "fneopt-scan-task/1"
#: task keys become file names: letters, digits and ``. _ = + -``, starting with a letter or digit
KEY_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._=+-]{0,199}$")


class ScanError(FneoptError):
    """A scan cannot start (bad keys, a result file of another task) or some of its tasks failed."""


def to_json_value(value: Any) -> Any:
    """``value`` as plain JSON types: numpy converted, tuples as lists, non-finite floats as None.

    Raises
    ------
    TypeError
        For values JSON cannot hold (objects other than those listed in the module docstring).
    """
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"mapping keys must be strings, got {k!r}")
            out[k] = to_json_value(v)
        return out
    if isinstance(value, (list, tuple)):
        return [to_json_value(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json_value(value.tolist())
    if isinstance(value, np.generic):
        return to_json_value(value.item())
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    raise TypeError(f"cannot store {type(value).__name__} {value!r} as JSON")


def task_path(out_dir: str | os.PathLike, key: str) -> Path:
    """Where the result of task ``key`` is stored."""
    return Path(out_dir) / "tasks" / f"{key}.json"


def write_json_atomic(path: Path, record: Mapping[str, Any]) -> None:
    """Write ``record`` (plain JSON types) to ``path`` so that readers see the old file or the whole new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(record, indent=1, allow_nan=False) + "\n").encode("utf-8"))


def read_record(path: Path) -> dict[str, Any] | None:
    """A task file's record, or None when it is missing, unreadable or not a task record."""
    try:
        with open(path, encoding="utf-8") as fh:
            record = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("format") != TASK_FORMAT or not isinstance(record.get("result"), dict):
        return None
    return record


def load_records(out_dir: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Every stored task record of a scan folder, by key (``task``, ``result``, ``seconds``, ``finished``)."""
    folder = Path(out_dir) / "tasks"
    records = {}
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
        record = read_record(path)
        if record is not None:
            records[str(record["key"])] = record
    return records


def _run_task(func: Callable[[Mapping], Mapping], task: dict[str, Any]) -> tuple[dict[str, Any], float]:
    """Worker side: call ``func`` and return its result as plain JSON types, with its wall time (s)."""
    start = time.perf_counter()
    result = func(task)
    if not isinstance(result, Mapping):
        raise TypeError(f"task {task.get('key')!r}: the function must return a mapping, got {type(result).__name__}")
    return to_json_value(result), time.perf_counter() - start


def _check_tasks(tasks: Sequence[Mapping]) -> list[dict[str, Any]]:
    plain = []
    seen: set[str] = set()
    for n, task in enumerate(tasks):
        if not isinstance(task, Mapping):
            raise ScanError(f"task {n} is not a mapping: {task!r}")
        key = task.get("key")
        if not isinstance(key, str) or not KEY_PATTERN.match(key):
            raise ScanError(f"task {n}: 'key' must be a string of letters, digits and . _ = + - (a file name), "
                            f"got {key!r}")
        if key in seen:
            raise ScanError(f"task {n}: duplicate key {key!r}")
        seen.add(key)
        try:
            plain.append(to_json_value(task))
        except TypeError as exc:
            raise ScanError(f"task {key!r}: {exc}") from None
    return plain


def require_dask() -> None:
    """Refuse, in one line, a dask run without dask.distributed installed.

    Raises
    ------
    ModelError
        dask.distributed is not installed (it is the ``dask`` extra).
    """
    import importlib.util

    if importlib.util.find_spec("dask") is None or importlib.util.find_spec("distributed") is None:
        raise ModelError("--dask / --scheduler need dask.distributed: pip install 'fneopt[dask]'")


@contextmanager
def dask_client(scheduler: str | None, n_workers: int, threads_per_worker: int):
    """A ``dask.distributed.Client``: a new LocalCluster on loopback, or one connected to ``scheduler``.

    Raises
    ------
    ModelError
        dask.distributed is not installed (it is the ``dask`` extra).
    """
    require_dask()
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler is None:
        # a task's compiled sampler or solver can hold the GIL for minutes, starving the worker's
        # heartbeats: with the default time-to-live (5 min) the scheduler then drops the worker and
        # its nanny restarts it, and the task starts over (it looped this way on 1000-disk packings).
        # Dask's statistical profiler walks the task thread's stack every 10 ms under the GIL: on the
        # eta-vs-mu tasks it took ~30% of each worker's CPU and stalled the task thread, so it is off
        with dask.config.set({"distributed.scheduler.worker-ttl": None, "distributed.worker.profile.enabled": False}):
            cluster = LocalCluster(n_workers=int(n_workers), threads_per_worker=int(threads_per_worker),
                                   processes=True, host="127.0.0.1", dashboard_address=":0",
                                   silence_logs=logging.ERROR)
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
    else:
        with Client(scheduler, timeout="30s") as client:
            yield client


def run_scan(
    tasks: Sequence[Mapping],
    func: Callable[[Mapping], Mapping],
    out_dir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    n_workers: int = 2,
    threads_per_worker: int = 1,
    progress: bool = False,
) -> pd.DataFrame:
    """Run ``func(task)`` for every task on Dask, storing each result as it finishes; resume on rerun.

    Parameters
    ----------
    tasks
        Mappings of JSON-representable values, each with a unique string ``"key"`` (used as the
        file name: letters, digits and ``. _ = + -``).
    func
        Maps a task (a plain dict) to a mapping of JSON-representable results. Runs in worker
        processes.
    out_dir
        Scan folder; results go to ``out_dir/tasks/<key>.json`` as records ``{"format", "key",
        "task", "result", "seconds", "finished"}``.
    scheduler
        None: start a LocalCluster on 127.0.0.1 for this call (``n_workers`` processes; its
        HTTP endpoint on a free port, ``dashboard_address=":0"``, as 8787 may be taken).
        Otherwise the address of a running scheduler (e.g. ``tcp://10.0.0.5:8786``).
    n_workers, threads_per_worker
        Size of the LocalCluster (ignored with ``scheduler``).
    progress
        Print one line per finished task on stderr.

    Returns
    -------
    pandas.DataFrame
        One row per task, in the order given: the task fields, then the result fields (a result
        field named like a task field gets the suffix ``_result``).

    Raises
    ------
    ScanError
        Invalid or duplicate keys; a stored result whose task differs from the given one (delete
        the file or use another folder); or failed tasks, after every other task has finished
        and been stored (the message names them; a rerun retries only those).
    """
    plain = _check_tasks(tasks)
    done: dict[str, dict[str, Any]] = {}
    pending = []
    for task in plain:
        path = task_path(out_dir, task["key"])
        record = read_record(path) if path.exists() else None
        if record is None:
            pending.append(task)
            continue
        if record.get("task") != task:
            raise ScanError(f"{path} holds the result of another task ({record.get('task')!r}, not {task!r}): "
                            "delete it or use another output folder")
        done[task["key"]] = record
    failures: list[tuple[str, str]] = []
    if pending:
        (Path(out_dir) / "tasks").mkdir(parents=True, exist_ok=True)
        from dask.distributed import as_completed

        with dask_client(scheduler, n_workers, threads_per_worker) as client:
            run_id = uuid.uuid4().hex[:8]
            futures = {client.submit(_run_task, func, task, key=f"fneopt-scan-{task['key']}-{run_id}", pure=False): task
                       for task in pending}
            for n, future in enumerate(as_completed(futures), start=1):
                task = futures[future]
                key = task["key"]
                if future.status != "finished":
                    exc = future.exception()
                    tb = "".join(traceback.format_exception_only(type(exc), exc)).strip()
                    failures.append((key, tb))
                    if progress:
                        print(f"[{n}/{len(pending)}] {key}: FAILED {tb}", file=sys.stderr, flush=True)
                    continue
                result, seconds = future.result()
                record = {"format": TASK_FORMAT, "key": key, "task": task, "result": result, "seconds": seconds,
                          "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
                write_json_atomic(task_path(out_dir, key), record)
                done[key] = record
                future.release()
                if progress:
                    print(f"[{n}/{len(pending)}] {key}: {seconds:.1f} s", file=sys.stderr, flush=True)
    if failures:
        names = ", ".join(k for k, _ in failures[:5]) + (" ..." if len(failures) > 5 else "")
        raise ScanError(f"{len(failures)} of {len(plain)} tasks failed ({names}); first: {failures[0][1]}; "
                        f"the other results are stored in {Path(out_dir) / 'tasks'}, and a rerun retries only these")
    return _frame(plain, done)


def finished(tasks: Sequence[Mapping], out_dir: str | os.PathLike) -> tuple[pd.DataFrame, list[str]]:
    """The rows of the tasks already stored in ``out_dir``, as :func:`run_scan` would return them
    (in the order given), and the keys of the tasks without a stored result; runs nothing.

    A stored record counts only if it holds this very task (a changed option is a new task)."""
    plain = _check_tasks(tasks)
    records = load_records(out_dir)
    done = {t["key"]: records[t["key"]] for t in plain if records.get(t["key"], {}).get("task") == t}
    return _frame([t for t in plain if t["key"] in done], done), [t["key"] for t in plain if t["key"] not in done]


def _frame(tasks: list[dict[str, Any]], done: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    rows = []
    for task in tasks:
        row = dict(task)
        for name, value in done[task["key"]]["result"].items():
            row[f"{name}_result" if name in task else name] = value
        rows.append(row)
    frame = pd.DataFrame(rows)
    for col in frame.columns:  # numeric columns with stored nulls become float NaN
        values = frame[col]
        if values.dtype == object and values.map(lambda v: v is None or isinstance(v, (int, float))).all() \
                and not values.map(lambda v: isinstance(v, bool)).any():
            frame[col] = values.astype(float)
    return frame
