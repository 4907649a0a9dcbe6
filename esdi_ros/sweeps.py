"""Sweeps beyond one machine: a batch's chunks of trajectories as tasks on a Dask cluster.

``esdi simulate … --grid/--scales --workers N`` starts a :class:`distributed.LocalCluster`
of N worker processes of one thread each on 127.0.0.1; ``--scheduler ADDRESS`` uses a
running cluster (its workers need this package installed at the same version).  Each task
carries one contiguous chunk of trajectories (:meth:`BatchProblem.subset
<esdi_ros.core.simulate.BatchProblem.subset>`: numbers only, no shared data that a lost
worker could take with it) and computes it over the whole run with the compiled batch
kernel, so a chunk's numbers are the local batch's bit for bit, whatever worker runs it.  The results are put back in trajectory
order, one per chunk.

A worker that dies mid-sweep is replaced by its nanny (LocalCluster) and the scheduler
recomputes the tasks it held: each chunk's future yields exactly one result, so nothing is
lost and nothing counted twice (``test/test_sweeps.py`` kills a worker process).

This module is imported only for ``--workers`` / ``--scheduler``: a plain batch never
imports Dask.
"""
from __future__ import annotations

import logging
import math
import re
import time

import numpy as np

from .core.errors import EsdiError, ParameterError
from .core.simulate import BatchProblem, BatchResult, batch_problem, chunk_bounds, ORBIT_PERIODS

#: a scheduler address: [protocol://]host:port
ADDRESS = re.compile(r'^(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$')
#: chunks per worker when --chunk is not given (a few, so that a slow or lost worker delays little)
CHUNKS_PER_WORKER = 4
#: seconds to wait for a scheduler given by --scheduler
CONNECT_TIMEOUT = 5.0


def check_address(address: str) -> str:
    """``address`` with the tcp:// default, or a ParameterError naming --scheduler."""
    m = ADDRESS.match(address.strip()) if isinstance(address, str) else None
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ParameterError(f'scheduler = {address!r}: expected a Dask scheduler address such as '
                             'tcp://HOST:PORT', 'scheduler')
    return address.strip() if m.group(1) else f'tcp://{address.strip()}'


def check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParameterError(f'workers = {workers!r}: expected a whole number of worker processes >= 1',
                             'workers')
    return workers


def _warm() -> float:
    """On a worker: compile or load the kernels before the sweep is timed."""
    from .core import compiled
    return compiled.load_seconds


def _solve(part: BatchProblem, lo: int):
    """On a worker: the chunk ``part`` (trajectories lo .. lo + part.size - 1) over the run."""
    st = part.solve(0, part.size)
    st.lo = lo
    return st


class Cluster:
    """A Dask client on a LocalCluster of ``workers`` processes (one thread each) or on the
    scheduler at ``scheduler``; a context manager that closes what it started."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None,
                 timeout: float = CONNECT_TIMEOUT):
        if (workers is None) == (scheduler is None):
            raise ParameterError('give either workers or a scheduler address', 'workers')
        self.workers = check_workers(workers) if workers is not None else None
        self.address = check_address(scheduler) if scheduler is not None else None
        self.timeout = timeout
        self.cluster = self.client = None

    def __enter__(self) -> 'Cluster':
        from distributed import Client, LocalCluster
        if self.address is not None:
            try:
                self.client = Client(self.address, timeout=self.timeout)
            except (OSError, TimeoutError) as err:
                raise EsdiError(f'--scheduler {self.address}: no Dask scheduler answered within '
                                f'{self.timeout:g} s ({type(err).__name__})') from None
        else:
            self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                        host='127.0.0.1', dashboard_address='127.0.0.1:0',
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    @property
    def size(self) -> int:
        """The workers the scheduler knows now."""
        return len(self.client.scheduler_info(n_workers=-1)['workers'])


def run_batch_dask(sc, initial_positions=None, scales=None, duration: float | None = None,
                   periods: int = ORBIT_PERIODS, workers: int | None = None, scheduler: str | None = None,
                   chunk: int | None = None, progress: bool = False, cluster: Cluster | None = None) -> BatchResult:
    """:func:`esdi_ros.core.simulate.run_batch` on Dask (module docstring): ``workers``
    local processes, or the scheduler at ``scheduler``, or an open ``cluster``.
    ``chunk``: trajectories per task (default: B / (4 x workers), rounded up).
    ``compute_s`` of the result is the sweep from the first task sent to the last result
    (the cluster's start and the workers' kernel loading excluded)."""
    problem = batch_problem(sc, initial_positions, scales, duration, periods)
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1):
        raise ParameterError(f'chunk = {chunk!r}: expected a whole number of trajectories per task >= 1',
                             'chunk')
    if cluster is None:
        with Cluster(workers, scheduler) as own:
            return _sweep(problem, own, chunk, progress, sc.field().outside_message)
    return _sweep(problem, cluster, chunk, progress, sc.field().outside_message)


def _sweep(problem: BatchProblem, cl: Cluster, chunk: int | None, progress: bool,
           outside_message) -> BatchResult:
    from distributed import as_completed
    client = cl.client
    n_workers = max(1, cl.size)
    if chunk is None:
        chunk = max(1, math.ceil(problem.size / (CHUNKS_PER_WORKER * n_workers)))
    bounds = chunk_bounds(problem.size, math.ceil(problem.size / chunk))
    client.run(_warm)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=problem.size, unit='traj', desc=f'sweep on {n_workers} Dask workers', mininterval=0.5)
    t0 = time.perf_counter()
    futures = {client.submit(_solve, problem.subset(lo, hi), lo, pure=False): i for i, (lo, hi) in enumerate(bounds)}
    states = [None] * len(bounds)
    try:
        for fut in as_completed(futures):
            i = futures[fut]
            states[i] = fut.result()
            if bar is not None:
                bar.update(bounds[i][1] - bounds[i][0])
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    problem.check_domain(np.concatenate([st.x for st in states]), outside_message)
    return problem.result(states, seconds)
