"""Table I jobs on a Dask cluster: ``jaxgran reproduce ... --scheduler tcp://HOST:8786``.

An existing engine, not a home-made one: each job is one task of ``dask.distributed`` that runs
or resumes its run folder with :func:`jaxgran.reproduce.run_job`, exactly as a local job does, so
a worker lost mid-job costs at most one checkpoint interval: the scheduler gives the task to
another worker, which resumes the folder from its last checkpoint (bit for bit, as every resume).

* **One results store**: the jobs' folder (``--out``) must be a folder every worker sees at the
  same path (a shared file system); the run files' digests and locks work there as on one
  machine, and two workers never write one run (the run's lock, and one task per job).
* **Joining, not duplicating**: a job's task key is made of the folder and the job
  (``jaxgran-<folder digest>-<RUN>-s<seed>``), so a second ``reproduce`` of the same study on the same
  scheduler gets the running tasks' results instead of starting them again.
* **Failures**: a scheduler that cannot be reached, or that goes away, is one line; the jobs'
  checkpoints stay in the folder and the same command resumes them.  A task whose worker died is
  retried by the scheduler (``allowed-failures``, Dask's default 3).

Workers are started as Dask starts them (``dask worker ADDRESS --nworkers N --nthreads 1``, or by
``dask-jobqueue`` on a batch cluster: docs/cluster.md); one thread per worker, one job per worker
at a time, ``JAXGRAN_NATIVE_THREADS`` in the worker's environment as on one machine.
Requires the optional extra: ``pip install 'jaxgran[cluster]'``.
"""
from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

from .errors import ConfigError, interrupt_pending
from .table1 import job_name

CONNECT_TIMEOUT_S = 20.0     # how long a client waits for the scheduler ($JAXGRAN_SCHEDULER_TIMEOUT)
POLL_S = 0.5


def _client(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--scheduler needs Dask distributed: pip install 'jaxgran[cluster]'") from None
    raw = os.environ.get("JAXGRAN_SCHEDULER_TIMEOUT", str(CONNECT_TIMEOUT_S))
    try:
        timeout = float(raw)
        if not timeout > 0:
            raise ValueError
    except ValueError:
        raise ConfigError(f"JAXGRAN_SCHEDULER_TIMEOUT = {raw!r} is not allowed: expected seconds > 0") from None
    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"--scheduler {address}: no Dask scheduler answered ({why}); start one with "
                          f"`dask scheduler` and workers with `dask worker {address}`") from None


def task_key(out, job: str, seed: int) -> str:
    """The job's task key on the scheduler: the same study (its folder) and job give the same key."""
    folder = hashlib.sha256(str(Path(out).resolve()).encode()).hexdigest()[:12]
    return f"jaxgran-{folder}-{job}-s{seed}"


def run_on_cluster(address, todo, job, out, cap=None, experiments=None, sets=(), twin="fixed", until_decided=False,
                   log=print):
    """Submit every (run, seed) job of ``todo`` to the scheduler at ``address`` as a task of ``job``
    (:func:`jaxgran.reproduce.cluster_job`, which a worker imports by name) and wait for all;
    returns their summaries in ``todo``'s order."""
    out = str(Path(out).resolve())
    experiments = str(Path(experiments).resolve()) if experiments else None
    Path(out).mkdir(parents=True, exist_ok=True)
    calls = [(task_key(out, job_name(r, twin), s), job, (r, s, out, cap, experiments, list(sets), twin, until_decided))
             for r, s in todo]

    def done(res, k, n):
        log(f"jaxgran reproduce: {res['run']} seed {res['seed']}: {res['status']} "
            f"({res['revolutions']:.1f} revolutions) [{k}/{n}]")

    return gather(address, calls, what=f"jaxgran reproduce: {len(todo)} jobs", where=f"results in {out}",
                  resume=f"the jobs' checkpoints are in {out}: run the same command again (on this or another "
                         f"scheduler) to resume them", on_done=done, log=log)


def gather(address, calls, what, where="", resume="run the same command again", on_done=None, log=print):
    """Submit ``calls`` (key, function, args) to the Dask scheduler at ``address`` and wait for all;
    returns their results in ``calls``' order.  ``key`` names the task on the scheduler (the same key:
    the same task, joined instead of run twice); ``function`` must be importable by the workers.  A
    scheduler that cannot be reached or goes away is one line (:class:`ConfigError`) saying ``resume``."""
    # distributed logs a lost connection as a traceback on stderr; here it is one line (below), so
    # its loggers are quiet while the client waits, and as they were afterwards (after its import,
    # which sets them up)
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ConfigError("--scheduler needs Dask distributed: pip install 'jaxgran[cluster]'") from None
    import logging
    quiet = {name: logging.getLogger(name).level for name in ("distributed", "distributed.client",
                                                              "distributed.core", "distributed.comm")}
    for name in quiet:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    try:
        return _wait(address, calls, what, where, resume, on_done, log)
    finally:
        for name, level in quiet.items():
            logging.getLogger(name).setLevel(level)


def _wait(address, calls, what, where, resume, on_done, log):
    client = _client(address)
    try:
        n_workers = len(client.scheduler_info().get("workers", {}))
        log(f"{what} to the scheduler at {address} ({n_workers} workers now)" + (f", {where}" if where else ""))
        futures = [client.submit(fn, *args, key=key, pure=False) for key, fn, args in calls]
        done = {}
        try:
            pending = list(futures)
            while pending:
                if interrupt_pending():
                    # the client stops waiting; running tasks finish on their workers (a thread
                    # cannot be stopped), the queued ones are dropped with this client
                    raise KeyboardInterrupt
                for f in [f for f in pending if f.done()]:
                    pending.remove(f)
                    done[f.key] = f.result()
                    if on_done:
                        on_done(done[f.key], len(done), len(calls))
                if pending and client.status in ("closed", "closing"):
                    raise OSError("the client's connection was closed")
                time.sleep(POLL_S)
        except ConfigError:
            raise
        except (OSError, TimeoutError) as e:
            raise ConfigError(f"--scheduler {address}: the scheduler went away ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''}); {resume}") from None
        except Exception as e:   # distributed's CancelledError, KilledWorker, CommClosedError, ...
            name = type(e).__name__
            if name in ("CancelledError", "CommClosedError", "FutureCancelledError"):
                raise ConfigError(f"--scheduler {address}: the scheduler went away ({name}); {resume}") from None
            if name == "KilledWorker":
                raise ConfigError(f"--scheduler {address}: a task killed every worker that tried it ({e}); "
                                  f"{resume}") from None
            raise
        return [done[key] for key, _, _ in calls]
    finally:
        try:
            client.close(timeout=5)
        except Exception:   # noqa: BLE001 - a scheduler already gone: nothing to close
            pass
