"""Run a campaign on any ``concurrent.futures``-style executor: chunks of flights out, rows back as they finish.

- The flights missing from the results directory are cut into chunks sized for the engine (the kernel flies
  hundreds at once; a SITL pair one), each chunk one task.
- Rows are written to the table as each chunk finishes (``hexlink.campaign.table``), so a run stopped at any point
  keeps every finished chunk and a re-run flies only what is missing.
- A chunk whose task fails (its worker died, the pool broke) is submitted again, up to ``RETRIES`` more times; a
  process pool that broke is replaced first. Dask reschedules the tasks of a worker that died by itself.
- Executors: a local process pool (default), or a Dask cluster (``--dask tcp://host:8786``, ``--dask local:N``).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from hexlink.campaign import engines
from hexlink.campaign.optional import dask_distributed
from hexlink.campaign.spec import CampaignSpec, Flight
from hexlink.campaign.table import ResultStore

RETRIES = 2
WINDOW_PER_WORKER = 2          # chunks in flight per pool worker: what a broken pool can take down with it
DASK_WINDOW = 64               # chunks in flight on a Dask cluster (its scheduler spreads them)


def run_chunk(engine: str, chunk: list[tuple[str, int, dict]]) -> list[dict]:
    """One task: a top-level function so that every executor can ship it."""
    return engines.fly_chunk(engine, chunk)


@dataclass
class CampaignRun:
    spec: CampaignSpec
    directory: Path
    flights: int = 0
    skipped: int = 0                  # already in the table when the run started
    flown: int = 0
    failed: int = 0                   # rows with an error
    retried_chunks: int = 0
    lost_chunks: list[int] = field(default_factory=list)    # chunks that failed every attempt
    wall_s: float = 0.0
    engine: str = ""
    executor: str = ""
    results: Path | None = None

    def summary(self) -> str:
        rate = self.flown / self.wall_s if self.wall_s > 0 else 0.0
        lines = [f"campaign {self.spec.name}: {self.flights} flights, {self.skipped} already done, {self.flown} flown "
                 f"in {self.wall_s:.1f} s ({rate:,.1f} flights/s) on {self.executor}, engine {self.engine}"]
        if self.failed:
            lines.append(f"  {self.failed} flight(s) ended with an error (column 'error' of the table)")
        if self.retried_chunks:
            lines.append(f"  {self.retried_chunks} time(s) a chunk was flown again after its task failed")
        if self.lost_chunks:
            lines.append(f"  {len(self.lost_chunks)} chunk(s) failed {RETRIES + 1} times and are missing: run again "
                         "to retry them")
        if self.results:
            lines.append(f"  results: {self.results}")
        return "\n".join(lines)


def chunks(flights: list[Flight], size: int) -> list[list[tuple[str, int, dict]]]:
    items = [(f.key, f.index, f.inputs) for f in flights]
    return [items[i:i + size] for i in range(0, len(items), size)]


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C: the flights whose chunks were written are kept, and the same command flies the rest."""

    def __init__(self, kept: int, total: int, directory: Path):
        super().__init__(f"interrupted: {kept} of {total} flights kept in {directory}; the same command resumes")


def _abandon(pool: ProcessPoolExecutor) -> None:
    """Stop a pool at once: no more tasks, and its workers ended rather than waited for (a chunk can take
    minutes). The pool's own list of its processes is the only handle on them."""
    # shutdown forgets the processes and the manager thread, so both are taken first
    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=5)
    # The pool's manager thread closes its wake-up pipe as it ends; until it has, the interpreter's exit hook may
    # write to the pipe as it closes ("Bad file descriptor" and a traceback after Ctrl-C): wait for it here.
    if manager is not None:
        manager.join(timeout=5)


@contextmanager
def make_executor(workers: int | None = None, dask: str | None = None):
    """(executor, description, rebuild): a process pool, or a Dask cluster's executor (``local:N`` starts one)."""
    if dask is None:
        n = workers or os.cpu_count() or 1
        holder = {"pool": ProcessPoolExecutor(max_workers=n)}

        def rebuild() -> Executor:
            holder["pool"].shutdown(wait=False, cancel_futures=True)
            holder["pool"] = ProcessPoolExecutor(max_workers=n)
            return holder["pool"]
        try:
            yield holder["pool"], f"a local pool of {n} process(es)", rebuild
        except BaseException:
            _abandon(holder["pool"])             # Ctrl-C or a failure: the chunks in flight are not waited for
            raise
        holder["pool"].shutdown(wait=True, cancel_futures=True)
        return
    distributed = dask_distributed("--dask")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster
    if dask.startswith("local:"):
        n = int(dask.split(":", 1)[1])
        if n < 1:
            raise ValueError("--dask local:N needs N >= 1 workers")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0")
        client = Client(cluster)
        where = f"a Dask LocalCluster of {n} worker process(es)"
    else:
        cluster, client = None, Client(dask)
        where = f"the Dask cluster at {dask}"
    try:
        yield client.get_executor(pure=False), where, None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_campaign(spec: CampaignSpec, directory: str | Path, engine: str | None = None, workers: int | None = None,
                 dask: str | None = None, progress: bool = True, limit: int | None = None) -> CampaignRun:
    """Fly every flight of ``spec`` that ``directory`` does not have yet; ``limit`` stops after that many."""
    engine = engine or spec.engine
    store = ResultStore(directory)
    if spec.source and Path(spec.source).exists():
        (store.dir / "campaign.toml").write_text(Path(spec.source).read_text())
    all_flights = spec.flights()
    done = store.done_keys()
    todo = [f for f in all_flights if f.key not in done]
    if limit is not None:
        todo = todo[:limit]
    out = CampaignRun(spec, store.dir, flights=len(all_flights), engine=engine,
                      skipped=sum(1 for f in all_flights if f.key in done))
    pending = chunks(todo, engines.chunk_size(engine, spec.chunk, [f.inputs for f in todo
                                                                  if "mission" not in f.inputs
                                                                  and "scenario" not in f.inputs]))
    bar = None
    if progress and todo:
        bar = tqdm(total=len(todo), desc=spec.name, unit="flight", dynamic_ncols=True, file=sys.stderr)
    t0 = time.perf_counter()
    try:
        with make_executor(workers, dask) as (executor, where, rebuild):
            out.executor = where
            _fly_chunks(executor, rebuild, engine, pending, store, out, bar, window=WINDOW_PER_WORKER * (workers or
                        os.cpu_count() or 1) if dask is None else DASK_WINDOW)
    except KeyboardInterrupt:
        if bar:
            bar.close()
        raise CampaignInterrupted(len(store.row_keys()), len(all_flights), store.dir) from None
    if bar:
        bar.close()
    out.wall_s = time.perf_counter() - t0
    order = {f.key: f.index for f in all_flights}
    if set(order) <= store.row_keys():           # every flight has its row (a failed one: its error)
        out.results = store.consolidate(order)
    else:
        store.drop_results()
    return out


def _fly_chunks(executor, rebuild, engine: str, pending: list, store: ResultStore, out: CampaignRun, bar,
                window: int) -> None:
    """Keep ``window`` chunks in flight; write each chunk's rows as it finishes; retry a failed task.

    A process pool that breaks (a worker died) fails every task it holds, the guilty one and the innocent. The
    chunks it held are then flown one at a time on a new pool, so that only a chunk that breaks a pool on its own
    uses up its attempts (RETRIES + 1); the others are flown again as if nothing had happened."""
    attempts = [0] * len(pending)
    queue = list(range(len(pending)))            # to fly, in order
    suspects: list[int] = []                     # held by a pool that broke: flown one at a time
    running: dict[Future, int] = {}
    alone = False                                # is the one chunk in flight a suspect flown alone?

    def submit(i: int) -> None:
        nonlocal executor
        if attempts[i] > RETRIES:
            out.lost_chunks.append(i)
            return
        attempts[i] += 1
        try:
            fut = executor.submit(run_chunk, engine, pending[i])
        except BrokenProcessPool:
            if rebuild is None:
                raise
            executor = rebuild()
            fut = executor.submit(run_chunk, engine, pending[i])
        running[fut] = i

    while queue or suspects or running:
        if suspects and not running:
            alone = True
            submit(suspects.pop(0))
        elif not suspects:
            alone = False
            while queue and len(running) < window:
                submit(queue.pop(0))
        if not running:
            continue
        finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
        broken: list[int] = []
        for fut in finished:
            i = running.pop(fut)
            try:
                rows = fut.result()
            except BrokenProcessPool:
                broken.append(i)
                continue
            except Exception as exc:             # noqa: BLE001 - the task failed (its worker died): retry it
                print(f"campaign: a chunk failed ({type(exc).__name__}: {exc}); flying it again", file=sys.stderr)
                out.retried_chunks += 1
                queue.insert(0, i)
                continue
            store.append(rows)
            out.flown += len(rows)
            out.failed += sum(1 for r in rows if r.get("error"))
            if bar:
                bar.update(len(rows))
        if broken:
            held = sorted({*broken, *running.values()})
            running.clear()
            out.retried_chunks += len(held)
            executor = rebuild() if rebuild is not None else executor
            if alone:
                suspects[:0] = held              # it broke a pool on its own: the attempt counts
            else:
                for j in held:                   # any of them may be innocent: the attempt does not count
                    attempts[j] -= 1
                suspects.extend(held)
