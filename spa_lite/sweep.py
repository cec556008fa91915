"""papermill sweeps: run one notebook for every point of a parameter grid.

Each point gets its own folder ``<out>/<point-name>/`` holding the executed notebook
(``notebook.ipynb``), ``params.json`` and one marker: ``RUNNING`` while it executes (host, pid,
job id; refreshed every 30 s), then ``DONE`` (written last, atomically) or ``FAILED`` (the
error in one line; the executed notebook, error included, stays). ``<out>/sweep.json`` holds
the plan and the summary (one record per point, totals). A rerun skips done points and runs
failed, interrupted and missing ones again; the notebooks' own caches make a re-executed point
cheap where it had got far. Every point's parameters are checked before the first one starts:
names against the notebook's ``parameters`` cell, values by the library's own checks
(:mod:`spa_lite.sweep_grid`), and the kernel must be installed. ``{out_dir}`` in a ``--set`` value
stands for the point's folder. A failed point is summarised in one line: the failing cell, its error and
the executed notebook's path.

    python -m spa_lite.sweep notebooks/01_pretrain.ipynb \\
        --grid mask_ratio=0.0,0.25,0.5,0.75 --set steps=2000 --set "fig_dir={out_dir}/figures" \\
        --out results/sweeps/mask_ratio --jobs 2
    python -m spa_lite.sweep notebooks/01_pretrain.ipynb --grid mask_ratio=0.0,0.5 --set preset=vit-b \\
        --out results/sweeps/vitb --executor submitit --slurm-partition gpu --slurm-gpus 1 --slurm-time 600
    python -m spa_lite.sweep status results/sweeps/mask_ratio

Exit status: 0 when every point is done, 1 when a point failed (or still runs elsewhere),
2 for bad arguments (one line, before any point runs). ``status`` exits 0 when every point is done, else 1.
"""
from __future__ import annotations

import os
import shutil
import socket
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Literal

import tyro

from spa_lite.utils.env import environment_info
from spa_lite.utils.io import atomic_write_json, read_json
from spa_lite.utils.validate import check_choice, check_kernel, check_range
# the grid and its checks live in sweep_grid; re-exported here (spa_lite.study imports them from here)
from spa_lite.sweep_grid import (check_parameters, grid_points, notebook_parameters, parse_assignments,  # noqa: F401
                                     parse_value, plan_sweep, point_name)

KERNEL = "spa-lite"
EXECUTORS = ("local", "submitit")  # local processes | one submitit job per point
CLUSTERS = ("slurm", "local", "debug")  # submitit back-ends: Slurm, LocalExecutor (tests), DebugExecutor
HEARTBEAT_S = 30  # a running point refreshes its RUNNING marker this often
STALE_AFTER_S = 300  # another host's RUNNING marker not refreshed for this long is an interrupted point
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def execute_point(notebook: str | os.PathLike, params: dict[str, Any], folder: str | os.PathLike,
                  kernel: str = KERNEL, progress: bool = True) -> str:
    """Execute ``notebook`` once with ``params`` (``out_dir`` = ``folder``) unless already done.

    Returns "skipped" when ``folder/DONE`` records the same parameters, else "done" after a
    successful execution. A failing execution raises and leaves no DONE marker (the
    executed notebook, with the error in it, stays in the folder for reading).
    """
    import papermill as pm

    folder = Path(folder)
    params = {**params, "out_dir": str(folder)}
    done = folder / "DONE"
    if done.is_file() and read_json(done).get("params") == params:
        return "skipped"
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / "params.json", {"notebook": str(notebook), "params": params})
    from spa_lite.utils.progress import progress_mode

    # papermill's cell bar redraws with carriage returns: only where a live bar belongs (a terminal)
    pm.execute_notebook(str(notebook), str(folder / "notebook.ipynb"), parameters=params, kernel_name=kernel,
                        progress_bar=progress and progress_mode() == "bar", cwd=str(Path(notebook).parent))
    atomic_write_json(done, {"params": params, "environment": environment_info()})
    return "done"


# ----------------------------------------------------------------------------- one point, with markers
def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def cores() -> int:
    """CPU cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def error_line(exc: BaseException, notebook: str | os.PathLike | None = None) -> str:
    """An exception as one line: papermill's failing cell and error, else ``Type: message``; with
    ``notebook`` (the executed notebook, error included) named at the end when it was saved."""
    from papermill.exceptions import PapermillExecutionError

    if isinstance(exc, PapermillExecutionError):
        text = f"In [{exc.exec_count}]: {exc.ename}: {exc.evalue}"
    else:
        text = f"{type(exc).__name__}: {exc}"
    text = " ".join(text.split())
    text = text if len(text) <= 500 else text[:497] + "..."
    if notebook is not None and Path(notebook).is_file():
        text += f" (executed notebook: {notebook})"
    return text


def mark_failed(folder: str | os.PathLike, params: dict[str, Any], error: str) -> None:
    """Write ``folder/FAILED`` (and drop ``RUNNING``): the point ran and raised ``error``."""
    folder = Path(folder)
    nb = folder / "notebook.ipynb"
    atomic_write_json(folder / "FAILED", {"error": error, "params": params, "finished": _now(),
                                          "host": socket.gethostname(),
                                          "notebook": str(nb) if nb.is_file() else None})
    (folder / "RUNNING").unlink(missing_ok=True)


def _job_id() -> str | None:
    env = os.environ
    if env.get("SLURM_ARRAY_JOB_ID"):
        return f"{env['SLURM_ARRAY_JOB_ID']}_{env.get('SLURM_ARRAY_TASK_ID', '')}"
    return env.get("SLURM_JOB_ID") or env.get("SUBMITIT_LOCAL_JOB_ID")


def run_point(notebook: str | os.PathLike, params: dict[str, Any], folder: str | os.PathLike,
              kernel: str = KERNEL, progress: bool = False, threads: int | None = None) -> dict[str, Any]:
    """Execute one point through :func:`execute_point`, recording it; never raises for the notebook.

    Returns ``{"status": "done" | "skipped" | "failed", "error": one line (failed only), "seconds"}``.
    ``threads`` sets ``OMP_NUM_THREADS`` & co. for the point's kernel (None: leave the environment).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if threads is not None:
        for var in THREAD_VARS:
            os.environ[var] = str(threads)
    full = {**params, "out_dir": str(folder)}
    running = folder / "RUNNING"
    (folder / "FAILED").unlink(missing_ok=True)
    atomic_write_json(running, {"host": socket.gethostname(), "pid": os.getpid(), "job_id": _job_id(),
                                "started": _now(), "threads": threads})
    stop = threading.Event()

    def beat() -> None:  # lets another host tell a live point from an interrupted one
        while not stop.wait(HEARTBEAT_S):
            try:
                os.utime(running)
            except OSError:
                return

    threading.Thread(target=beat, daemon=True).start()
    t0 = time.time()
    try:
        rec: dict[str, Any] = {"status": execute_point(notebook, params, folder, kernel=kernel, progress=progress)}
    except Exception as e:  # the sweep goes on: the point is recorded as failed
        rec = {"status": "failed", "error": error_line(e, folder / "notebook.ipynb")}
        mark_failed(folder, full, rec["error"])
    finally:
        stop.set()
        running.unlink(missing_ok=True)
    rec["seconds"] = round(time.time() - t0, 1)
    return rec


def pid_alive(pid: int) -> bool:
    """Does process ``pid`` of this host still run (a zombie does not)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _alive(marker: dict, path: Path) -> bool:
    if marker.get("host") == socket.gethostname() and isinstance(marker.get("pid"), int):
        return pid_alive(marker["pid"])
    try:
        return time.time() - path.stat().st_mtime < STALE_AFTER_S
    except FileNotFoundError:
        return False


def _read(path: Path) -> dict | None:
    try:
        return read_json(path)
    except (OSError, ValueError):
        return None


def _same_point(a: dict, b: dict) -> bool:
    # out_dir is this very folder, however it was spelled (relative, absolute, before a move)
    return {k: v for k, v in a.items() if k != "out_dir"} == {k: v for k, v in b.items() if k != "out_dir"}


def point_state(folder: str | os.PathLike, params: dict[str, Any] | None = None) -> dict[str, str]:
    """``{"state": "done" | "running" | "failed" | "pending", "detail": ...}`` of one point folder.

    ``done`` needs a DONE marker (with ``params``, when given); a RUNNING marker whose process
    is gone (same host) or silent for ``STALE_AFTER_S`` (another host) is an interrupted point,
    i.e. pending.
    """
    folder = Path(folder)
    done = _read(folder / "DONE")
    stale = ""
    if done is not None:
        if params is None or _same_point(done.get("params", {}), params):
            return {"state": "done", "detail": ""}
        stale = "DONE marker of other parameters"
    run = _read(folder / "RUNNING")
    if run is not None:
        if _alive(run, folder / "RUNNING"):
            job = f", job {run['job_id']}" if run.get("job_id") else ""
            return {"state": "running", "detail": f"pid {run.get('pid')} on {run.get('host')}{job} "
                                                  f"since {run.get('started')}"}
        stale = "interrupted (its RUNNING marker is stale)"
    failed = _read(folder / "FAILED")
    if failed is not None:
        return {"state": "failed", "detail": failed.get("error", "")}
    return {"state": "pending", "detail": stale}


# ----------------------------------------------------------------------------- executors
@dataclass
class SlurmOptions:
    """Resources of each point's job under ``executor="submitit"``."""

    partition: str | None = None  # Slurm partition (None: the cluster's default)
    time_min: int = 240  # wall-time limit per point, minutes
    cpus: int = 4  # CPU cores per point (its OMP_NUM_THREADS on Slurm)
    gpus: int = 0  # GPUs per point
    mem_gb: float | None = None  # memory per point, GB (None: the partition's default)
    cluster: str = "slurm"  # slurm | local (submitit's LocalExecutor: subprocesses) | debug (in-process)

    def __post_init__(self) -> None:
        check_choice("cluster", self.cluster, CLUSTERS)
        check_range("time_min", self.time_min, 1, integer=True)
        check_range("cpus", self.cpus, 1, integer=True)
        check_range("gpus", self.gpus, 0, integer=True)
        if self.mem_gb is not None:
            check_range("mem_gb", self.mem_gb, 0.0, lo_inclusive=False)


def _sequential(todo: list[dict], notebook, kernel, progress) -> Iterator[tuple[int, dict]]:
    for i, r in enumerate(todo):
        yield i, run_point(notebook, r["params"], r["folder"], kernel, progress)


def _pool(todo: list[dict], notebook, kernel, jobs: int) -> Iterator[tuple[int, dict]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    workers = min(jobs, len(todo))
    threads = max(1, cores() // workers)
    # spawn, not fork: the driver may hold torch's thread pools (validators import it)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        futs = {pool.submit(run_point, notebook, r["params"], r["folder"], kernel, False, threads): i
                for i, r in enumerate(todo)}
        for fut in as_completed(futs):
            i = futs[fut]
            try:
                yield i, fut.result()
            except Exception as e:  # the worker process died (killed, out of memory)
                err = error_line(e)
                mark_failed(todo[i]["folder"], todo[i]["params"], err)
                yield i, {"status": "failed", "error": err}
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def submitit_executor(slurm: SlurmOptions, folder: str | os.PathLike, jobs: int | None = None,
                      name: str = "sweep"):
    """A submitit executor with ``slurm``'s resources per job (logs and pickles under ``folder``)."""
    import submitit

    ex = submitit.AutoExecutor(folder=folder, cluster=slurm.cluster)
    params: dict[str, Any] = dict(name=name, timeout_min=slurm.time_min, cpus_per_task=slurm.cpus,
                                  gpus_per_node=slurm.gpus)
    if slurm.mem_gb is not None:
        params["mem_gb"] = slurm.mem_gb
    if slurm.partition:
        params["slurm_partition"] = slurm.partition
    if jobs is not None:
        params["slurm_array_parallelism"] = jobs
    ex.update_parameters(**params)  # slurm_* keys are ignored by the local / debug executors
    return ex


def _submitit(todo: list[dict], notebook, kernel, jobs: int | None, slurm: SlurmOptions,
              folder: Path) -> Iterator[tuple[int, dict]]:
    import submitit

    ex = submitit_executor(slurm, folder, jobs, name=f"sweep-{folder.parent.name}")
    # on Slurm a point owns its cpus; the local executor starts every point at once on this machine;
    # the debug executor runs them one by one in this process (threads left as they are)
    threads = {"slurm": slurm.cpus, "local": max(1, cores() // len(todo)), "debug": None}[slurm.cluster]
    with ex.batch():
        handles = [ex.submit(run_point, notebook, r["params"], r["folder"], kernel, False, threads) for r in todo]
    for r, h in zip(todo, handles):
        r["job_id"] = str(h.job_id)
    yield -1, {}  # job ids are known: let the caller record them
    order = handles if slurm.cluster == "debug" else submitit.helpers.as_completed(
        handles, poll_frequency=1 if slurm.cluster == "local" else 15)
    for h in order:
        i = handles.index(h)
        try:
            yield i, h.result()
        except Exception as e:  # the job itself failed: timeout, preemption, node failure
            err = error_line(e)
            mark_failed(todo[i]["folder"], todo[i]["params"], err)
            yield i, {"status": "failed", "error": err}


# ----------------------------------------------------------------------------- the sweep
def _refuse_shared_writes(todo: list[dict], how: str) -> None:
    """Points run at once must not write one folder (e.g. 06_ablations' shared pre-training runs)."""
    writers: dict[str, list[str]] = {}
    for r in todo:
        for folder in r.get("shared", []):
            writers.setdefault(folder, []).append(r["name"])
    clash = {f: names for f, names in writers.items() if len(names) > 1}
    if clash:
        f, names = next(iter(clash.items()))
        raise ValueError(f"points {names} would write {f} at the same time ({how}; {len(clash)} such folders); "
                         f"allowed: jobs=1 with the local executor (the points then share it in turn), or a grid "
                         f"whose points write distinct folders")


def _totals(records: list[dict]) -> dict[str, int]:
    t = {s: 0 for s in ("done", "skipped", "failed", "running", "pending")}
    for r in records:
        t[r["status"]] += 1
    return {"points": len(records), **t}


def run_sweep(notebook: str | os.PathLike, grid: dict[str, list], out: str | os.PathLike,
              base: dict[str, Any] | None = None, kernel: str = KERNEL, progress: bool = True,
              jobs: int | None = None, executor: str = "local", slurm: SlurmOptions | None = None) -> list[dict]:
    """Execute ``notebook`` for every grid point (``base`` parameters beneath, the point on top).

    Each point's ``out_dir`` is its own folder. ``executor="local"`` runs ``jobs`` points at once
    in local processes (each with ``cores // jobs`` threads; ``jobs`` None or 1: one after another
    in this process); ``"submitit"`` submits one job per point with ``slurm``'s resources (``jobs``
    caps how many run at once). Every point is validated before the first starts. Returns one
    record per point (``name``, ``params``, ``folder``, ``status`` in {"done", "skipped", "failed",
    "running"}, ``error`` for failed ones); a failed point does not stop the others.
    """
    check_choice("executor", executor, EXECUTORS)
    check_kernel("kernel", kernel)  # papermill would fail every point with NoSuchKernel
    if jobs is not None:
        check_range("jobs", jobs, 1, integer=True)
    slurm = slurm if slurm is not None else SlurmOptions()
    if not isinstance(slurm, SlurmOptions):
        raise ValueError(f"slurm={slurm!r} must be a SlurmOptions")
    if executor == "submitit" and slurm.cluster == "slurm" and shutil.which("sbatch") is None:
        raise ValueError("executor='submitit' with cluster='slurm' needs sbatch on PATH; allowed: a Slurm login "
                         "node, or cluster='local' / 'debug' (--submitit-cluster)")
    # absolute: the notebooks resolve a relative out_dir from the repository root, not from the cwd,
    # and a Slurm job may start elsewhere; resume ignores how out_dir was spelled (see point_state)
    out = Path(out).resolve()
    both = sorted(set(grid) & set(base or {}))
    if both:  # the grid would silently override --set
        raise ValueError(f"parameters {both} are given both by --grid and by --set; allowed: each parameter in one "
                         f"of them (--grid to sweep it, --set to fix it)")
    records = plan_sweep(notebook, grid, out, base)
    nb = str(Path(notebook).resolve())
    for r in records:  # resume: done points are skipped, failed and interrupted ones run again
        st = point_state(r["folder"], r["params"])
        if st["state"] == "done":
            r["status"] = "skipped"
        elif st["state"] == "running":
            r.update(status="running", detail=f"not started again: still running ({st['detail']})")
    todo = [r for r in records if r["status"] == "pending"]
    if executor == "submitit" or (jobs or 1) > 1:
        _refuse_shared_writes(todo, f"executor={executor!r}, jobs={jobs}")
    meta = {"notebook": str(notebook), "grid": grid, "base": dict(base or {}), "executor": executor,
            "jobs": jobs, "slurm": vars(slurm) if executor == "submitit" else None, "started": _now(),
            "environment": environment_info()}

    def save(finished: bool = False) -> None:
        atomic_write_json(out / "sweep.json", {**meta, "finished": _now() if finished else None,
                                               "totals": _totals(records), "points": records})

    save()
    from spa_lite.utils.progress import progress as tqdm

    bar = tqdm(total=len(records), initial=len(records) - len(todo), desc="sweep", unit="point",
               disable=not progress or not todo)
    if not todo:
        runs: Iterator[tuple[int, dict]] = iter(())
    elif executor == "submitit":
        runs = _submitit(todo, nb, kernel, jobs, slurm, out / ".submitit")
    elif jobs is None or jobs == 1:
        runs = _sequential(todo, nb, kernel, progress)
    else:
        runs = _pool(todo, nb, kernel, jobs)
    try:
        for i, res in runs:
            if i >= 0:
                todo[i].update(res)
                bar.set_postfix(failed=sum(r["status"] == "failed" for r in records), refresh=False)
                bar.update(1)
                if res["status"] == "failed" and progress:
                    bar.write(f"failed  {todo[i]['name']}: {res['error']}")
            save()
    finally:
        bar.close()
    save(finished=True)
    return records


def sweep_status(out: str | os.PathLike) -> list[dict]:
    """Per point of the sweep folder ``out``: ``name``, ``folder``, ``state``, ``detail`` (markers decide)."""
    out = Path(out)
    meta = _read(out / "sweep.json")
    if meta is not None:
        points = [(r["name"], r["params"]) for r in meta["points"]]
    else:  # a folder of point folders without the summary: every sub-folder with params.json
        points = [(d.name, (_read(d / "params.json") or {}).get("params"))
                  for d in sorted(out.iterdir() if out.is_dir() else []) if (d / "params.json").is_file()]
    if not points:
        raise ValueError(f"out={str(out)!r} is not a sweep folder (no sweep.json, no point folders)")
    return [{"name": n, "folder": str(out / n), **point_state(out / n, p)} for n, p in points]


# ----------------------------------------------------------------------------- CLI
@dataclass
class StatusArgs:
    """done / running / failed / pending per point of a sweep folder"""

    out: tyro.conf.Positional[str]
    """the sweep folder (its sweep.json and point folders)"""


@dataclass
class SweepArgs:
    """Sweep a notebook over a parameter grid with papermill, one resumable folder per point."""

    notebook: tyro.conf.Positional[str]
    """the notebook to execute (its parameters cell is checked)"""
    out: str
    """sweep folder; one sub-folder per point"""
    grid: tuple[str, ...] = ()
    """NAME=V1,V2,...: a swept parameter and its values (repeatable; the grid is the product)"""
    set: tuple[str, ...] = ()
    """NAME=VALUE: a fixed parameter for every point (repeatable); {out_dir} in it is the point's folder"""
    kernel: str = KERNEL
    """Jupyter kernel"""
    jobs: int | None = None
    """points at once: local processes with cores//N threads each (default 1); with --executor submitit, the
    most jobs running at once (default: no cap)"""
    executor: Literal[EXECUTORS] = "local"
    """local processes, or one submitit job per point"""
    slurm_partition: str | None = None
    """submitit: partition (default: the cluster's)"""
    slurm_time: int | None = None
    """submitit: minutes per point (240)"""
    slurm_cpus: int | None = None
    """submitit: CPU cores per point (4)"""
    slurm_gpus: int | None = None
    """submitit: GPUs per point (0)"""
    slurm_mem: float | None = None
    """submitit: memory per point in GB"""
    submitit_cluster: Literal[CLUSTERS] | None = None
    """submitit: slurm (default), local (subprocesses, no Slurm) or debug (in this process)"""


PROG = "python -m spa_lite.sweep"


def status_main(argv: list[str]) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    args, code = parse_cli(StatusArgs, argv, prog=f"{PROG} status")
    if args is None:
        return code
    try:
        points = sweep_status(args.out)
    except ValueError as e:
        print(f"{PROG} status: error: {e}", file=sys.stderr)
        return 2
    width = max(len(p["name"]) for p in points)
    for p in points:
        print(f"{p['state']:8s} {p['name']:{width}s}  {p['detail']}".rstrip())
    counts = {s: sum(p["state"] == s for p in points) for s in ("done", "running", "failed", "pending")}
    print(f"{len(points)} points: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return 0 if counts["done"] == len(points) else 1


def main(argv: list[str] | None = None) -> int:
    from spa_lite.utils.tyro_cli import parse_cli

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["status"]:
        return status_main(argv[1:])
    args, code = parse_cli(SweepArgs, argv, prog=PROG, description=__doc__, config=(tyro.conf.UseAppendAction,))
    if args is None:
        return code
    given = {k: v for k, v in dict(partition=args.slurm_partition, time_min=args.slurm_time, cpus=args.slurm_cpus,
                                   gpus=args.slurm_gpus, mem_gb=args.slurm_mem,
                                   cluster=args.submitit_cluster).items() if v is not None}
    try:
        if given and args.executor != "submitit":
            raise ValueError(f"--slurm-* / --submitit-cluster options {sorted(given)} need --executor submitit")
        from spa_lite.utils.validate import check_out_dir

        check_out_dir("out", args.out)
        records = run_sweep(args.notebook, parse_assignments(args.grid, multi=True), args.out,
                            base=parse_assignments(args.set, multi=False), kernel=args.kernel, jobs=args.jobs,
                            executor=args.executor, slurm=SlurmOptions(**given))
    except ValueError as e:  # one line, no usage: the message names the parameter and what is allowed
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    for r in records:
        note = r.get("error") or r.get("detail") or ""
        print(f"{r['status']:8s} {r['folder']}  {note}".rstrip())
    t = _totals(records)
    print(f"{t['points']} points: {t['done']} done, {t['skipped']} skipped (done before), {t['failed']} failed, "
          f"{t['running']} running elsewhere; summary in {Path(args.out) / 'sweep.json'}")
    return 0 if t["failed"] == 0 and t["running"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
