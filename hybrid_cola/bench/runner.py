"""Benchmark suites and their runner (orchestration only).

`bench.suites.make_suite` expands a suite name into `EpisodeConfig`s; `run_suite` runs them in worker
processes (backend "local": a multiprocessing pool on this machine) or as Ray tasks (backend
"ray": a local Ray instance or a cluster, `hybrid_cola.parallel.ray_backend`) and keeps `out_dir`
up to date after EVERY finished episode, so that a killed run keeps what finished:

- `config.json`    written at the start: resolved suite config, every episode config, versions,
                   the backend and its workers (and, after a resume, "resumes": when, at which
                   commit, how many were done, on which backend).
- `episodes.jsonl` one record per finished episode (appended, flushed and fsync'ed).
- `metrics.json`   rows + per-controller summary (`hybrid_cola.bench.report.build_metrics`).
- `plot_logs/<index>.npz` the part of the first episode of each cell's log that a plot draws
                   (`plots.plot_log`), written before that episode's record.
- `table.md` (`hybrid_cola.bench.report`), `metrics_bars.png`, ... (`hybrid_cola.bench.plots`) at the end.

One run at a time writes out_dir: it holds `out_dir/.lock` (`hybrid_cola.folder_lock`) from
before it reads or removes anything until it returns; a second run into the same folder stops
with FolderBusyError. Every file but episodes.jsonl is written atomically (`hybrid_cola.atomic_io`: tmp file, fsync,
os.replace). `run_suite(..., resume=True)` continues a killed run: it keeps the finished records
(a truncated last line is dropped), runs the rest and rebuilds metrics.json, table.md and the
plots from all records and the stored plot logs; the result equals an uninterrupted run's but
for the timing fields (wall_time_s, realtime_factor, started_utc, resumes). Both backends give
the same records but for the timing fields: an episode is a function of its config alone.

The episode loop (`hybrid_cola.sim.episode`) is imported by the workers, when they run an episode.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import os
import platform
import shutil
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_cola import registry
from hybrid_cola.atomic_io import write_json_atomic, write_text_atomic
from hybrid_cola.bench import plots, report
from hybrid_cola.bench.records import (
    PLOT_LOG_DIR,
    BenchOutputError,
    append_record,
    cell_key,
    config_dict,
    decimate_log,
    episode_record,
    jsonable,
    load_plot_log,
    load_records,
    write_plot_log,
)
from hybrid_cola.bench.suites import SuiteSpec
from hybrid_cola.folder_lock import exclusive_folder
from hybrid_cola.parallel import ray_backend
from hybrid_cola.procenv import THREAD_ENV_VARS, single_threaded_env, single_threaded_torch
from hybrid_cola.robots.g1 import RobotDescriptionError
from hybrid_cola.validation import is_int

# Exceptions that abort the whole suite instead of being recorded as a failed episode.
FATAL_EXCEPTIONS: tuple[type[BaseException], ...] = (RobotDescriptionError,)
EpisodeFn = Callable[[Any], Any]
# The files and folder `run_suite` writes into out_dir (`force=True` removes them first).
RESULT_FILES: tuple[str, ...] = ("config.json", "episodes.jsonl", "metrics.json", "table.md") + plots.PLOT_FILES


def run_configured_episode(cfg: Any) -> Any:
    """The default episode function: `sim.episode.run_episode` with the controller that
    `cfg.controller` names (`registry.make_controller`, with `cfg.policy_file` if set)."""
    from hybrid_cola.sim.episode import run_episode

    return run_episode(cfg, registry.make_controller(cfg.controller, cfg.policy_file or None, cfg.ablate))


def _run_task(task: tuple[int, Any, bool, EpisodeFn]) -> tuple[int, dict[str, Any], dict[str, np.ndarray] | None]:
    """Worker: run one episode -> (index, record, decimated log or None). Never raises, except FATAL."""
    index, cfg, keep_log, episode_fn = task
    try:
        result = episode_fn(cfg)
    except FATAL_EXCEPTIONS:
        raise
    except Exception as exc:  # noqa: BLE001 - an episode's crash is a recorded failure
        error = f"{type(exc).__name__}: {exc}"
        return index, episode_record(index, cfg, error=error, error_traceback=traceback.format_exc()), None
    record = episode_record(index, cfg, result)
    log = decimate_log(result.log) if keep_log and result.log else None
    return index, record, log


def _init_worker() -> None:
    for var in THREAD_ENV_VARS:
        os.environ[var] = "1"
    single_threaded_torch()


@contextlib.contextmanager
def _torch_single_threaded() -> Iterator[None]:
    """torch at one thread while in-process episodes run (as in the pool's workers: the learned
    controllers then compute the same and run ~3x faster on a shared core), restored after."""
    threads = single_threaded_torch()
    try:
        yield
    finally:
        if threads is not None:
            sys.modules["torch"].set_num_threads(threads)


def _iter_results(tasks: list[tuple], workers: int) -> Iterator[tuple[int, dict[str, Any], dict | None]]:
    """Results in completion order: in-process for workers == 1, else a spawn pool."""
    if workers == 1:
        with single_threaded_env(), _torch_single_threaded():
            for task in tasks:
                yield _run_task(task)
        return
    with single_threaded_env():
        pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_init_worker)
    try:
        yield from pool.imap_unordered(_run_task, tasks, chunksize=1)
    except BaseException:  # a fatal episode error, Ctrl-C, or the consumer stopped early
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()


def _package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("hybrid-cola", "mujoco", "placo", "pin", "numpy"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def spec_dict(spec: SuiteSpec) -> dict[str, Any]:
    """The JSON form of a suite spec, as config.json / metrics.json["config"]["spec"] hold it."""
    return jsonable(dataclasses.asdict(spec))


def resolved_config(configs: Sequence[Any], workers: int, spec: SuiteSpec | None = None,
                    backend: dict[str, Any] | None = None) -> dict[str, Any]:
    """What `config.json` holds (without the episode list, this is metrics.json's "config").

    backend: {"backend": name, "workers": n, ["ray": RayInfo.as_dict()]} (`_open_backend`); default local.
    """
    return {
        "suite": spec.name if spec else configs[0].suite,
        "spec": spec_dict(spec) if spec else None,
        "seed": spec.seed if spec else min(int(c.seed) for c in configs),
        "episodes_total": len(configs),
        "workers": workers,
        **(backend or {"backend": "local"}),
        "versions": _package_versions(),
        "git_commit": _git_commit(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


ResultIter = Iterator[tuple[int, dict[str, Any], dict | None]]


@contextlib.contextmanager
def _open_backend(backend: str, address: str | None, workers: int | None,
                  n_tasks: int) -> Iterator[tuple[dict[str, Any], Callable[[list[tuple]], ResultIter]]]:
    """(what config.json records of the backend, tasks -> results in completion order).

    local: `resolve_workers` processes (`_iter_results`). ray: a Ray session (`ray_session`: the
    cluster at `address`, or a local instance of `resolve_workers(workers)` CPUs), open for the
    block; `workers` episodes at most in flight (default: the cluster's CPUs), each a Ray task of
    one CPU running `_run_task`. With no task to run no Ray session is opened.
    """
    if backend == "local" or n_tasks == 0:
        n = resolve_workers(workers, n_tasks)
        yield {"backend": backend, "workers": n}, lambda tasks: _iter_results(tasks, n)
        return
    local_cpus = None if address is not None else resolve_workers(workers, n_tasks)
    with ray_backend.ray_session(address, local_cpus) as info:
        n = resolve_workers(workers if workers is not None else max(1, info.cluster_cpus), n_tasks)
        yield ({"backend": backend, "workers": n, "ray": info.as_dict()},
               lambda tasks: ray_backend.imap_unordered(_run_task, tasks, max_in_flight=n))


def resolve_workers(workers: int | None, n_episodes: int) -> int:
    """`workers` (default os.cpu_count()), capped at the number of episodes; >= 1."""
    if workers is None:
        workers = os.cpu_count() or 1
    if not is_int(workers) or workers < 1:
        raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")
    return max(1, min(int(workers), n_episodes))


def _first_difference(old: Any, new: Any, path: str = "") -> str | None:
    """The dotted path of the first leaf where two JSON documents differ ("" at the top), or None."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in list(old) + [k for k in new if k not in old]:
            if key not in old or key not in new:
                return f"{path}{key}"
            found = _first_difference(old[key], new[key], f"{path}{key}.")
            if found is not None:
                return found
        return None
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(old, new)):
            found = _first_difference(a, b, f"{path}{i}.")
            if found is not None:
                return found
        return None
    return None if old == new else path.rstrip(".")


def _lookup(document: Any, dotted: str) -> Any:
    for part in dotted.split(".") if dotted else ():
        document = document[int(part)] if isinstance(document, list) else document.get(part)
    return document


def check_resume_episodes(config_path: Path, saved: Sequence[Any], episodes: Sequence[Any]) -> None:
    """BenchOutputError naming the first episode field where `episodes` (the JSON episode configs
    of this invocation) differ from `saved` (config.json["episodes"] of the run to resume)."""
    if len(saved) != len(episodes):
        raise BenchOutputError(f"--resume: {config_path} holds {len(saved)} episodes, this invocation "
                               f"has {len(episodes)}; resume with the arguments of the original run")
    for i, (old, new) in enumerate(zip(saved, episodes)):
        field = _first_difference(old, new)
        if field is not None:
            raise BenchOutputError(
                f"--resume: episode {i} differs from {config_path} in field {field!r} "
                f"({_lookup(old, field)!r} there, {_lookup(new, field)!r} now); "
                "resume with the arguments of the original run")


def _remove_results(out_dir: Path) -> None:
    """Remove the files `run_suite` writes (RESULT_FILES, PLOT_LOG_DIR) from out_dir; others stay."""
    for name in RESULT_FILES:
        (out_dir / name).unlink(missing_ok=True)
    if (out_dir / PLOT_LOG_DIR).is_dir():
        shutil.rmtree(out_dir / PLOT_LOG_DIR)


def _finished_records(out_dir: Path, episodes: Sequence[Any], resume: bool,
                      force: bool) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    """(the saved config.json or None, {index: record} of the finished episodes to keep).

    Without resume: {} (BenchOutputError if episodes.jsonl holds a record and not force), after
    removing the old result files (`_remove_results`). With resume: the records whose config equals the
    episode config of their index, after `check_resume_episodes`.
    """
    records = load_records(out_dir) if (out_dir / "episodes.jsonl").is_file() else []
    if not resume:
        if records and not force:
            raise BenchOutputError(f"output folder {out_dir} already holds {len(records)} finished episodes "
                                   "(episodes.jsonl): continue them with --resume or overwrite them with --force")
        _remove_results(out_dir)  # nothing finished there, or force: start afresh
        return None, {}
    config_path = out_dir / "config.json"
    if not config_path.is_file():
        if records:
            raise BenchOutputError(f"--resume: {out_dir} has episodes.jsonl but no config.json")
        _remove_results(out_dir)
        return None, {}
    try:
        saved = json.loads(config_path.read_text(encoding="utf-8"))
        saved_episodes = saved["episodes"]
    except (ValueError, KeyError, TypeError) as exc:  # ValueError: JSONDecodeError, UnicodeDecodeError
        raise BenchOutputError(f"--resume: {config_path} is not a bench config.json ({exc})") from None
    check_resume_episodes(config_path, saved_episodes, episodes)
    done: dict[int, dict[str, Any]] = {}
    for record in records:
        index = record.get("index")
        if is_int(index) and 0 <= index < len(episodes) and record.get("config") == episodes[index]:
            done.setdefault(int(index), record)
    return saved, done


def run_suite(
    configs: Sequence[Any],
    out_dir: str | Path,
    workers: int | None = None,
    episode_fn: EpisodeFn | None = None,
    *,
    spec: SuiteSpec | None = None,
    progress: bool = True,
    write_report: bool = True,
    resume: bool = False,
    force: bool = False,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run every episode config and write the results to `out_dir` (see the module docstring).

    Args:
        configs: episode configs (`make_suite`); dataclasses with controller, scenario, object,
            seed, suite fields.
        out_dir: output folder (created).
        workers: episodes run at once. local: processes (default os.cpu_count()); 1 runs in
            this process, more use a `spawn` multiprocessing pool with single-threaded BLAS/OpenMP
            and imap_unordered. ray: Ray tasks in flight (default: the cluster's CPUs; a local
            instance gets this many CPUs, default os.cpu_count()).
        episode_fn: cfg -> EpisodeResult, picklable (module level) when workers > 1 or ray; default
            `run_configured_episode`. An episode that raises is recorded as a
            failure with its exception text and the suite goes on, except for
            `FATAL_EXCEPTIONS` (missing robot description), which abort it.
        spec: the suite spec, recorded in config.json.
        progress: show a tqdm progress bar on stderr.
        write_report: write table.md and the plots at the end.
        resume: continue the run in out_dir: its config.json must hold the same episode configs
            (else BenchOutputError naming the first differing field); the episodes recorded in
            episodes.jsonl are kept (an episode that raised counts as finished), the others run.
            Without config.json and records it starts afresh.
        force: remove the results in out_dir (RESULT_FILES, plot_logs/) first. Without resume
            or force, an episodes.jsonl with a finished episode is a BenchOutputError. Another
            run_suite holding out_dir (any process) is a FolderBusyError before anything is read
            or removed (`hybrid_cola.folder_lock`).
        backend: "local" (multiprocessing on this machine) or "ray" (Ray tasks; BackendError if
            ray is not installed or the cluster cannot be reached). Same records either way.
        address: the Ray cluster to run on (backend "ray"; None: a local Ray instance).

    Returns:
        The metrics.json document ({"suite", "rows", "summary", "config", "progress"}), over all
        finished episodes (kept and new).
    """
    configs = list(configs)
    if not configs:
        raise ValueError("configs: no episodes to run")
    if resume and force:
        raise ValueError("resume and force exclude each other (--resume continues a run, --force overwrites it)")
    ray_backend.check_backend(backend, address)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episodes = json.loads(json.dumps([config_dict(c) for c in configs], allow_nan=False))
    with exclusive_folder(out_dir, "bench results folder"):
        saved, done = _finished_records(out_dir, episodes, resume, force)
        episode_fn = episode_fn or run_configured_episode
        remaining = [i for i in range(len(configs)) if i not in done]
        with _open_backend(backend, address, workers, len(remaining)) as (backend_info, iter_results):
            if saved is None:
                config = resolved_config(configs, backend_info["workers"], spec, backend_info)
            else:
                config = {k: v for k, v in saved.items() if k != "episodes"}
                config["resumes"] = list(config.get("resumes") or []) + [{
                    "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "episodes_done": len(done),
                    **backend_info, "git_commit": _git_commit()}]
            write_json_atomic(out_dir / "config.json", {**config, "episodes": episodes})
            return _run_remaining(configs, out_dir, config, done, remaining, episode_fn, iter_results,
                                  progress=progress, write_report=write_report)


def _run_remaining(configs: list[Any], out_dir: Path, config: dict[str, Any], done: dict[int, dict[str, Any]],
                   remaining: list[int], episode_fn: EpisodeFn, iter_results: Callable[[list[tuple]], ResultIter],
                   *, progress: bool, write_report: bool) -> dict[str, Any]:
    """`run_suite` after config.json: run the `remaining` episodes (`iter_results`), append each
    record, keep metrics.json and the plot logs up to date, write the report; the metrics."""
    suite = config["suite"]

    first_of_cell: dict[report.RowKey, int] = {}
    for i, cfg in enumerate(configs):
        first_of_cell.setdefault(cell_key(cfg), i)
    keep = set(first_of_cell.values())
    logs: dict[report.RowKey, dict[str, np.ndarray]] = {}
    for key, i in first_of_cell.items():
        if i in done and (log := load_plot_log(out_dir / PLOT_LOG_DIR / f"{i}.npz")) is not None:
            logs[key] = log
    tasks = [(i, configs[i], i in keep, episode_fn) for i in remaining]

    from tqdm import tqdm

    records: list[dict[str, Any]] = sorted(done.values(), key=lambda r: r["index"])
    jsonl_path = out_dir / "episodes.jsonl"
    write_text_atomic(jsonl_path, "".join(json.dumps(r, allow_nan=False) + "\n" for r in records))
    metrics = report.build_metrics(suite, records, config, len(configs))
    write_json_atomic(out_dir / "metrics.json", metrics)
    bar = tqdm(total=len(configs), initial=len(records), desc=f"{suite} suite", unit="ep", disable=not progress)
    try:
        jsonl = open(jsonl_path, "a", encoding="utf-8")
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(jsonl_path)) from exc
    with jsonl, bar:
        for index, record, log in iter_results(tasks):
            key = report.row_key(record)
            plotted = None if log is None else plots.plot_log(suite, key, log)
            if plotted is not None:  # before the record: a recorded episode has its plot log
                write_plot_log(out_dir / PLOT_LOG_DIR / f"{index}.npz", plotted)
                logs[key] = plotted
            records.append(record)
            append_record(jsonl, jsonl_path, record)
            metrics = report.build_metrics(suite, records, config, len(configs))
            write_json_atomic(out_dir / "metrics.json", metrics)
            bar.update(1)
            bar.set_postfix(failed=sum(1 for r in records if r["fell"]))
    if write_report:
        report.write_table_md(metrics, out_dir / "table.md")
        plots.write_plots(metrics, logs, out_dir)
    return metrics
