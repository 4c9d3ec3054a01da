"""The EOF build on Dask: the passes of `build.py`, one task per chunk of whole profiles, partials added up.

Memory stays bounded by the chunk size whatever the input size: a task reads its chunk (a CSV byte range, a
NetCDF profile range, a group of ITP files, or synthetic blocks), runs QC and gridding, and returns only its
partial sums (per-level moments, the 39 x 39 Gram blocks, weight moments, kernel sums on 100 points). Nothing is
persisted between passes; each pass reads the input again, which is what lets it exceed the cluster's memory.

Schedulers (``vo eof build --dask [SCHEDULER]``):

- ``threads`` (default), ``processes``, ``sync``: Dask's local schedulers;
- ``local``: a `distributed.LocalCluster` on 127.0.0.1 (one worker process per core, one thread each);
- ``tcp://HOST:PORT`` (or ``HOST:PORT``): an existing `distributed` scheduler. Every worker must be able to import
  this package (the same virtual-ocean version) and to read the input paths (a shared file system).

The EOFs come from the eigen-decomposition of the Gram matrix instead of the SVD of the anomaly matrix; the two
agree to round-off (tests/test_eof_dask.py). Dask is imported only here, only when asked.
"""

from __future__ import annotations

import time

from .build import (
    EofBuild, assemble, decompose_gram, finish_shapes, make_plan, task_kde, task_level_stats, task_mean_gram,
    task_weight_stats,
)
from .errors import BuildConfigError, EofError
from .kde import kde_density, make_kde_plan

__all__ = ["build_on_dask", "LOCAL_SCHEDULERS"]

LOCAL_SCHEDULERS = ("threads", "processes", "sync", "synchronous")


class _Runner:
    """Runs one task per chunk on the chosen scheduler and adds the partial results as they come in."""

    def __init__(self, scheduler: str, progress, client=None):
        self.scheduler = scheduler
        self.progress = progress
        self.client = client
        self.cluster = None
        self.owns_client = client is None and scheduler not in LOCAL_SCHEDULERS
        if client is None and scheduler not in LOCAL_SCHEDULERS:
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                raise EofError("the distributed scheduler needs the scale extra: pip install '.[scale]'") from None
            if scheduler == "local":
                self.cluster = LocalCluster(host="127.0.0.1", threads_per_worker=1, processes=True, dashboard_address=None)
                self.client = Client(self.cluster)
            else:
                address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
                try:
                    self.client = Client(address, timeout=30)
                except OSError as exc:
                    raise EofError(f"no Dask scheduler answers at {address}: {exc}") from None

    def close(self) -> None:
        if self.owns_client and self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def _report(self, stage: str, done: int, total: int, started: float) -> None:
        if self.progress is not None and (done == total or done % max(1, total // 10) == 0):
            self.progress(f"{stage}: {done}/{total} chunks ({time.monotonic() - started:.1f} s)")

    def reduce(self, stage: str, function, chunks, *args):
        started = time.monotonic()
        total = len(chunks)
        if self.client is not None:
            from distributed import as_completed

            futures = [self.client.submit(function, c[0], c[1], *args, pure=False) for c in chunks]
            result = None
            for done, future in enumerate(as_completed(futures), start=1):
                part = future.result()
                future.release()
                result = part if result is None else result + part
                self._report(stage, done, total, started)
            return result
        import dask
        from dask.callbacks import Callback

        runner = self

        class Count(Callback):
            done = 0

            def _posttask(self, key, value, dsk, state, worker_id):  # noqa: ARG002 - Dask's callback signature
                Count.done += 1
                runner._report(stage, Count.done, total, started)

        tasks = [dask.delayed(function, pure=False)(c[0], c[1], *args) for c in chunks]
        scheduler = "sync" if self.scheduler == "synchronous" else self.scheduler
        with Count():
            parts = dask.compute(*tasks, scheduler=scheduler)
        result = parts[0]
        for part in parts[1:]:
            result = result + part
        return result


def build_on_dask(source, config, scheduler: str = "threads", profiles_per_chunk: int = 50_000, progress=None,
                  client=None) -> EofBuild:
    """The Dask build of `source` (see sources.py); `client` may be an existing `distributed.Client`."""
    try:
        import dask  # noqa: F401 - fail early with the install hint
    except ImportError:
        raise EofError("--dask needs the scale extra: pip install '.[scale]'") from None
    config.validate()
    if profiles_per_chunk < 1:
        raise BuildConfigError("profiles_per_chunk", profiles_per_chunk, "must be at least 1")
    chunks = [(source, c) for c in source.chunks(profiles_per_chunk)]
    if not chunks:
        raise EofError(f"{source.description}: no profiles to read")
    runner = _Runner(scheduler, progress, client)
    try:
        if progress:
            progress(f"{source.description}: {len(chunks)} chunks of up to {profiles_per_chunk} profiles on {scheduler}")
        stats = runner.reduce("pass 1/4 level statistics", task_level_stats, chunks, config)
        plan = make_plan(stats, config)
        gram = runner.reduce("pass 2/4 mean and Gram matrix", task_mean_gram, chunks, config, plan)
        dec = decompose_gram(gram, plan, stats.qc + gram.qc)
        shapes = finish_shapes(dec, config)
        weights = runner.reduce("pass 3/4 weight statistics", task_weight_stats, chunks, config, plan, dec.mean_mps, shapes)
        kde_plan = make_kde_plan(weights, config)
        sums = runner.reduce("pass 4/4 KDE kernel sums", task_kde, chunks, config, plan, dec.mean_mps, shapes, kde_plan)
    finally:
        runner.close()
    density = kde_density(sums, kde_plan)
    return assemble(dec, shapes, weights, kde_plan, density, plan, stats.qc + gram.qc, config, source.description,
                    f"dask ({scheduler if client is None else 'client'})")
