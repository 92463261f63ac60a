"""The Dask cluster of a study: a local cluster, SLURM or PBS jobs (dask-jobqueue), or a running
scheduler."""
from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

from .spec import BATCH_WORKERS, ClusterSpec, parse_bytes, walltime_s
from .worker import ignore_interrupt_plugin

def machine_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@contextlib.contextmanager
def open_client(spec: ClusterSpec, cores: int, n_runs: int, scheduler: str | None = None,
                log_directory: Path | None = None, dashboard: str | None = None):
    """A Dask client: joined to `scheduler`, or on a cluster made from `spec` and closed afterwards.
    `dashboard`: the address of the Dask dashboard of a cluster made here (e.g. ":8787"; needs
    bokeh), None for none. Yields (client, cluster or None, number of workers asked for)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client, None, None
        return
    # the workers' statistical profiler costs a few % of a core each, for nothing here
    with dask.config.set({"distributed.scheduler.allowed-failures": spec.retries,
                          "distributed.worker.profile.enabled": False}):
        if spec.kind == "local":
            n = min(spec.workers or max(1, machine_cores() // cores), n_runs)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   memory_limit=spec.memory or "auto", dashboard_address=dashboard)
        else:
            n = min(spec.workers or BATCH_WORKERS, n_runs)
            cluster = _batch_cluster(spec, cores, log_directory, dashboard)
            cluster.scale(jobs=n)
    try:
        with Client(cluster) as client:
            if spec.kind == "local":
                client.register_plugin(ignore_interrupt_plugin())
            yield client, cluster, n
    finally:
        cluster.close()


def worker_lifetime_s(walltime: int) -> int | None:
    """Seconds after which a batch worker retires, a little before its job's walltime; None for a
    walltime under 3 minutes, too short to retire before it: the batch system's kill at the
    walltime ends the worker then."""
    lifetime = walltime - max(120, walltime // 20)
    return lifetime if lifetime >= 60 else None


def _batch_cluster(spec: ClusterSpec, cores: int, log_directory: Path | None, dashboard: str | None = None):
    """SLURM or PBS jobs of one worker process with one thread each, asking for `cores` CPUs."""
    import dask_jobqueue

    lifetime = worker_lifetime_s(walltime_s(spec.walltime))
    memory = spec.memory or "2GB"
    kw = dict(cores=1, processes=1, memory=memory, walltime=spec.walltime, account=spec.account,
              queue=spec.queue, interface=spec.interface, python=sys.executable, job_name="embankment",
              worker_extra_args=["--lifetime", f"{lifetime}s"] if lifetime else [],
              log_directory=str(log_directory) if log_directory else None,
              **({"scheduler_options": {"dashboard_address": dashboard}} if dashboard else {}))
    if spec.kind == "slurm":
        if cores == 1:
            return dask_jobqueue.SLURMCluster(**kw)
        # MPI slots are tasks: one job of `cores` tasks (not one task of `cores` CPUs) for mpirun
        return dask_jobqueue.SLURMCluster(job_directives_skip=["-n 1", "--cpus-per-task"],
                                          job_extra_directives=["--nodes=1", f"--ntasks={cores}", "--cpus-per-task=1"], **kw)
    from dask_jobqueue.pbs import pbs_format_bytes_ceil

    mem = pbs_format_bytes_ceil(parse_bytes(memory))
    return dask_jobqueue.PBSCluster(resource_spec=f"select=1:ncpus={cores}:mpiprocs={cores}:mem={mem}", **kw)
