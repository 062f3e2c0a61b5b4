"""Monte Carlo of multi-cycle assembly: defect statistics and success probability.

:func:`monte_carlo` runs independent shots of :func:`~tweezer_opt.simulate.cycles.assemble`
and summarises them per cycle: defect histograms (the paper's Fig. 10), the
defect-free probability with a Wilson score interval, mean moves, assembly time
and compute time.

Reproducibility: shot ``i`` uses ``np.random.SeedSequence(seed).spawn(shots)[i]``
(built directly from its spawn key), so a given seed gives the same outcomes
whatever the number of workers, the chunking or the backend. Only the measured
compute times differ between runs.

Backends: in-process (``workers=1``), a :class:`concurrent.futures.ProcessPoolExecutor`
(``workers>1``; ``forkserver`` start method, ``spawn`` where unavailable) or a Dask
cluster (``scheduler=`` an address or a ``distributed.Client``; install
``tweezer_opt[dask]``). Each worker process (or Dask worker thread) prepares the
planner once and reuses it for every shot.
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tweezer_opt.errors import InvalidOptionsError
from tweezer_opt.hardware.calibration import Calibration
from tweezer_opt.models.layout import Layout
from tweezer_opt.planner import Planner
from tweezer_opt.simulate.cycles import assemble
from tweezer_opt.simulate.losses import LossModel
from tweezer_opt.solvers.registry import get_solver

__all__ = [
    "CycleSummary",
    "MonteCarloResult",
    "monte_carlo",
    "plot_defect_histograms",
    "summary_markdown",
    "wilson_interval",
]

Progress = bool | Callable[[int], None] | None


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Args:
        successes: Number of successes k.
        trials: Number of trials n (0 gives the uninformative ``(0, 1)``).
        confidence: Two-sided confidence level in (0, 1).

    Raises:
        InvalidOptionsError: ``confidence`` outside (0, 1) or ``successes`` outside [0, n].
    """
    if not 0.0 < confidence < 1.0:
        raise InvalidOptionsError(f"confidence must be in (0, 1), got {confidence!r}")
    if trials < 0 or not 0 <= successes <= trials:
        raise InvalidOptionsError(
            f"need 0 <= successes <= trials, got successes={successes}, trials={trials}"
        )
    if trials == 0:
        return 0.0, 1.0
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return lo, hi


class CycleSummary(BaseModel):
    """Statistics after ``cycle`` rearrangement cycles (at most; shots stop when defect-free).

    Attributes:
        cycle: Number of cycles allowed, from 1.
        shots_run: Shots that actually performed this cycle.
        defect_histogram: ``defect_histogram[d]``: shots with ``d`` defects on the
            image after (at most) ``cycle`` cycles, ``d = 0..N``.
        defect_free: Shots with no defect.
        p_defect_free: ``defect_free / shots``.
        ci_low: Lower end of the Wilson interval of ``p_defect_free``.
        ci_high: Upper end.
        mean_defects: Mean defects.
        mean_moves: Mean moves of this cycle over the shots that ran it (0 if none).
        mean_assembly_s: Mean duration of this cycle over the shots that ran it.
        mean_compute_s: Mean planner time of this cycle over the shots that ran it.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    cycle: int
    shots_run: int
    defect_histogram: list[int]
    defect_free: int
    p_defect_free: float
    ci_low: float
    ci_high: float
    mean_defects: float
    mean_moves: float
    mean_assembly_s: float
    mean_compute_s: float


class MonteCarloResult(BaseModel):
    """Result of :func:`monte_carlo`.

    Attributes:
        layout_name: Layout label.
        n_traps: M.
        n_targets: N.
        solver: Solver name.
        solver_options: Solver options.
        loss: The loss model.
        shots: Number of shots.
        cycles: Maximum cycles per shot.
        seed: Root seed (the entropy drawn when ``seed=None`` was given).
        confidence: Level of the Wilson intervals.
        backend: ``"serial"``, ``"processes"`` or ``"dask"``.
        workers: Worker processes (``processes``) or Dask workers (``dask``).
        wall_s: Wall time of the whole run.
        cpu_s: CPU time spent in the shots, summed over workers (excludes start-up
            and planner preparation); ``cpu_s / wall_s`` shows how many cores the
            run actually got.
        mean_atoms_loaded: Mean atoms on the loading image.
        initial_defect_histogram: Defects on the loading image.
        per_cycle: One summary per cycle count ``1..cycles``.
        mean_total_moves: Mean moves per shot over all cycles.
        mean_total_assembly_s: Mean total assembly time per shot.
        mean_total_compute_s: Mean total planner time per shot.
        shot_defects: Per shot, defects after ``1..cycles`` cycles.
        shot_moves: Per shot, moves of cycles ``1..cycles`` (0: not run).
        shot_assembly_s: Per shot, duration of cycles ``1..cycles`` (0: not run).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    layout_name: str
    n_traps: int
    n_targets: int
    solver: str
    solver_options: dict[str, Any]
    loss: LossModel
    shots: int
    cycles: int
    seed: int
    confidence: float
    backend: str
    workers: int
    wall_s: float
    cpu_s: float
    mean_atoms_loaded: float
    initial_defect_histogram: list[int]
    per_cycle: list[CycleSummary]
    mean_total_moves: float
    mean_total_assembly_s: float
    mean_total_compute_s: float
    shot_defects: list[list[int]] = Field(repr=False)
    shot_moves: list[list[int]] = Field(repr=False)
    shot_assembly_s: list[list[float]] = Field(repr=False)

    def p_defect_free(self, cycles: int | None = None) -> float:
        """Defect-free probability after (at most) ``cycles`` cycles (default: all)."""
        k = self.cycles if cycles is None else cycles
        if not 1 <= k <= self.cycles:
            raise InvalidOptionsError(f"cycles must be in 1..{self.cycles}, got {k!r}")
        return self.per_cycle[k - 1].p_defect_free

    def outcomes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(defects, moves, assembly_s)`` as (shots, cycles) arrays (no compute times)."""
        return (
            np.asarray(self.shot_defects, dtype=np.int64),
            np.asarray(self.shot_moves, dtype=np.int64),
            np.asarray(self.shot_assembly_s, dtype=float),
        )


# --- work units --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Job:
    """Everything a worker needs; pickled once per chunk (a few kB)."""

    layout: Layout
    solver: str
    options: dict[str, Any]
    loss: LossModel
    cycles: int
    calibration: Calibration | None
    key: str


_cache = threading.local()


def _planner(job: _Job) -> Planner:
    """The job's planner, prepared once per worker process/thread."""
    planners: dict[str, Planner] = getattr(_cache, "planners", None) or {}
    _cache.planners = planners
    if job.key not in planners:
        planners.clear()  # one geometry at a time per worker keeps memory bounded
        planners[job.key] = Planner(job.layout, job.solver, **job.options)
    return planners[job.key]


def _init_worker(job: _Job) -> None:
    _planner(job)


# Columns of a chunk's result rows: atoms loaded, initial defects, CPU seconds of the
# shot (thread time: right for processes and Dask worker threads alike), then per
# cycle (defects after, moves, assembly_s, compute_s).
_HEAD = 3
_PER_CYCLE = 4


def _run_chunk(job: _Job, entropy: int, shots: Sequence[int]) -> np.ndarray:
    planner = _planner(job)
    rows = np.zeros((len(shots), _HEAD + _PER_CYCLE * job.cycles))
    for r, i in enumerate(shots):
        cpu0 = time.thread_time()
        ss = np.random.SeedSequence(entropy, spawn_key=(int(i),))
        res = assemble(planner, job.loss, job.cycles, seed=ss, calibration=job.calibration)
        rows[r, 0] = res.loaded.sum()
        rows[r, 1] = res.initial_defects
        rows[r, 2] = time.thread_time() - cpu0
        for c in range(job.cycles):
            base = _HEAD + _PER_CYCLE * c
            rows[r, base] = res.defects_after(c + 1)
            if c < len(res.cycles):
                st = res.cycles[c]
                rows[r, base + 1 : base + 4] = (st.moves, st.assembly_s, st.compute_s)
    return rows


def _chunks(shots: int, workers: int) -> list[range]:
    size = max(1, min(250, math.ceil(shots / (8 * workers))))
    return [range(a, min(a + size, shots)) for a in range(0, shots, size)]


def _progress_sink(progress: Progress, total: int) -> tuple[Callable[[int], None], Any]:
    if callable(progress):
        return progress, None
    if progress is False:
        return (lambda _n: None), None
    from tqdm import tqdm

    disable = None if progress is None else False  # None: tqdm's own "is a terminal" test
    bar = tqdm(total=total, desc="simulate", unit="shot", disable=disable)
    return bar.update, bar


def _run_serial(job: _Job, entropy: int, chunks: list[range]) -> Iterator[tuple[range, np.ndarray]]:
    for ch in chunks:
        yield ch, _run_chunk(job, entropy, ch)


def _mp_context() -> multiprocessing.context.BaseContext:
    """``forkserver`` with this module preloaded (workers fork from a clean, imported
    server: fast, and no fork of a threaded parent); ``spawn`` where unavailable."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        return ctx
    return multiprocessing.get_context("spawn")


def _run_processes(
    job: _Job, entropy: int, chunks: list[range], workers: int
) -> Iterator[tuple[range, np.ndarray]]:
    ctx = _mp_context()
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(job,)
    ) as pool:
        futures = {pool.submit(_run_chunk, job, entropy, ch): ch for ch in chunks}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()


_CONNECT_TIMEOUT_S = 10


def _run_dask(
    job: _Job, entropy: int, chunks: list[range], scheduler: Any
) -> Iterator[tuple[range, np.ndarray]]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise InvalidOptionsError(
            "scheduler= needs dask.distributed; install it with pip install 'tweezer_opt[dask]'"
        ) from exc
    if isinstance(scheduler, Client):
        client, own = scheduler, False
    elif isinstance(scheduler, str):
        try:
            client = Client(scheduler, timeout=f"{_CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InvalidOptionsError(
                f"cannot connect to the Dask scheduler {scheduler!r} within "
                f"{_CONNECT_TIMEOUT_S} s: {exc}"
            ) from exc
        own = True
    else:
        raise InvalidOptionsError(
            f"scheduler must be an address string or a distributed.Client, got "
            f"{type(scheduler).__name__}"
        )
    try:
        # a random key, not the content hash: two runs of the same job from two
        # clients would share one key, and the first to finish would release the
        # data under the other's tasks ("lost dependencies")
        job_future = client.scatter(job, broadcast=True, hash=False)
        futures = {
            client.submit(_run_chunk, job_future, entropy, list(ch), pure=False): ch
            for ch in chunks
        }
        for fut in dask_completed(list(futures)):
            yield futures[fut], fut.result()
    finally:
        if own:
            client.close()


def _dask_workers(scheduler: Any) -> int:
    from distributed import Client

    if isinstance(scheduler, Client):
        return len(scheduler.scheduler_info().get("workers", {}))
    return 0


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InvalidOptionsError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def monte_carlo(
    layout: Layout,
    solver: str = "lsap2",
    shots: int = 1000,
    loss: LossModel | None = None,
    cycles: int = 2,
    seed: int | None = 0,
    workers: int = 1,
    scheduler: Any = None,
    progress: Progress = None,
    solver_options: dict[str, Any] | None = None,
    calibration: Calibration | None = None,
    confidence: float = 0.95,
) -> MonteCarloResult:
    """Simulate ``shots`` independent multi-cycle assemblies.

    Args:
        layout: The layout.
        solver: Registered solver name.
        shots: Number of shots.
        loss: Loss and loading model (default ``LossModel()``).
        cycles: Maximum rearrangement cycles per shot.
        seed: Root seed; ``None`` draws one (recorded in the result).
        workers: Processes on this machine (1: in-process). Ignored with ``scheduler``.
        scheduler: Dask scheduler address or ``distributed.Client`` to run on.
        progress: ``None``: a tqdm bar on an interactive terminal only; ``True``
            / ``False``: always / never; a callable gets the number of shots done.
        solver_options: Options of the solver.
        calibration: Motion parameters for the timing model.
        confidence: Level of the Wilson intervals.

    Returns:
        Per-cycle histograms and statistics, and the per-shot outcomes.

    Raises:
        InvalidOptionsError: Non-positive ``shots``, ``cycles`` or ``workers``, a
            negative ``seed``, bad ``confidence``, bad or unreachable ``scheduler``,
            or bad solver options.
        SolverNotFoundError: Unknown solver.
    """
    shots = _positive_int("shots", shots)
    cycles = _positive_int("cycles", cycles)
    workers = _positive_int("workers", workers)
    wilson_interval(0, 1, confidence)  # validates confidence before the long run
    options = dict(solver_options or {})
    get_solver(solver)(**options)  # name and options fail fast, without preparing
    loss = loss if loss is not None else LossModel()
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
    ):
        raise InvalidOptionsError(f"seed must be an integer >= 0 or None, got {seed!r}")
    root = np.random.SeedSequence(seed)
    entropy = int(root.entropy)  # type: ignore[arg-type]
    digest = hashlib.sha1(
        layout.to_json().encode() + repr((solver, sorted(options.items()))).encode()
    ).hexdigest()
    job = _Job(layout, solver, options, loss, cycles, calibration, digest)

    if scheduler is not None:
        backend, n_workers = "dask", _dask_workers(scheduler)
        chunks = _chunks(shots, max(n_workers, 2))
        runner = _run_dask(job, entropy, chunks, scheduler)
    elif workers > 1:
        backend, n_workers = "processes", workers
        chunks = _chunks(shots, workers)
        runner = _run_processes(job, entropy, chunks, workers)
    else:
        backend, n_workers = "serial", 1
        chunks = _chunks(shots, 1)
        runner = _run_serial(job, entropy, chunks)

    rows = np.zeros((shots, _HEAD + _PER_CYCLE * cycles))
    update, bar = _progress_sink(progress, shots)
    t0 = time.perf_counter()
    try:
        for ch, block in runner:
            rows[ch.start : ch.stop] = block
            update(len(ch))
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    return _summarise(layout, job, rows, entropy, confidence, backend, n_workers, wall, shots)


def _summarise(
    layout: Layout,
    job: _Job,
    rows: np.ndarray,
    entropy: int,
    confidence: float,
    backend: str,
    workers: int,
    wall: float,
    shots: int,
) -> MonteCarloResult:
    n = layout.n_targets
    cyc = job.cycles
    per = rows[:, _HEAD:].reshape(shots, cyc, _PER_CYCLE)
    defects = per[:, :, 0].astype(np.int64)
    moves = per[:, :, 1].astype(np.int64)
    assembly = per[:, :, 2]
    compute = per[:, :, 3]
    summaries = []
    for c in range(cyc):
        ran = moves[:, c] > 0
        k = int((defects[:, c] == 0).sum())
        lo, hi = wilson_interval(k, shots, confidence)
        summaries.append(
            CycleSummary(
                cycle=c + 1,
                shots_run=int(ran.sum()),
                defect_histogram=np.bincount(defects[:, c], minlength=n + 1).tolist(),
                defect_free=k,
                p_defect_free=k / shots,
                ci_low=lo,
                ci_high=hi,
                mean_defects=float(defects[:, c].mean()),
                mean_moves=float(moves[ran, c].mean()) if ran.any() else 0.0,
                mean_assembly_s=float(assembly[ran, c].mean()) if ran.any() else 0.0,
                mean_compute_s=float(compute[ran, c].mean()) if ran.any() else 0.0,
            )
        )
    return MonteCarloResult(
        layout_name=layout.name or "points",
        n_traps=layout.n_traps,
        n_targets=n,
        solver=job.solver,
        solver_options=job.options,
        loss=job.loss,
        shots=shots,
        cycles=cyc,
        seed=entropy,
        confidence=confidence,
        backend=backend,
        workers=workers,
        wall_s=wall,
        cpu_s=float(rows[:, 2].sum()),
        mean_atoms_loaded=float(rows[:, 0].mean()),
        initial_defect_histogram=np.bincount(rows[:, 1].astype(np.int64), minlength=n + 1).tolist(),
        per_cycle=summaries,
        mean_total_moves=float(moves.sum(axis=1).mean()),
        mean_total_assembly_s=float(assembly.sum(axis=1).mean()),
        mean_total_compute_s=float(compute.sum(axis=1).mean()),
        shot_defects=defects.tolist(),
        shot_moves=moves.tolist(),
        shot_assembly_s=assembly.tolist(),
    )


# --- reporting ---------------------------------------------------------------------------


def summary_markdown(result: MonteCarloResult) -> str:
    """A Markdown table of the per-cycle statistics of ``result``."""
    pct = 100 * result.confidence
    lines = [
        f"| cycles | shots run | P(defect-free) | {pct:g} % Wilson CI | mean defects | "
        "mean moves | mean assembly ms | mean compute ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in result.per_cycle:
        lines.append(
            f"| {c.cycle} | {c.shots_run} | {c.p_defect_free:.4f} | "
            f"[{c.ci_low:.4f}, {c.ci_high:.4f}] | {c.mean_defects:.2f} | {c.mean_moves:.1f} | "
            f"{c.mean_assembly_s * 1e3:.1f} | {c.mean_compute_s * 1e3:.2f} |"
        )
    return "\n".join(lines)


def plot_defect_histograms(
    results: MonteCarloResult | Sequence[MonteCarloResult],
    path: Any,
    labels: Sequence[str] | None = None,
    max_defects: int | None = None,
    reference: Sequence[float] | None = None,
) -> None:
    """Defect histograms after each cycle, one panel per cycle (the paper's Fig. 10b).

    Args:
        results: One or more results (same number of cycles), drawn side by side.
        path: PNG file to write.
        labels: Legend labels (default: solver names).
        max_defects: Last defect count on the x axis (default: 99th percentile).
        reference: Per cycle, a defect-free probability to mark (e.g. the paper's).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = [results] if isinstance(results, MonteCarloResult) else list(results)
    if not res:
        raise InvalidOptionsError("plot_defect_histograms needs at least one result")
    names = list(labels) if labels is not None else [r.solver for r in res]
    cyc = min(r.cycles for r in res)
    if max_defects is None:
        counts = np.asarray(res[0].per_cycle[0].defect_histogram)
        cdf = np.cumsum(counts) / counts.sum()
        max_defects = max(5, int(np.searchsorted(cdf, 0.99)) + 1)
    x = np.arange(max_defects + 1)
    width = 0.8 / len(res)
    fig, axes = plt.subplots(1, cyc, figsize=(4.2 * cyc, 3.4), sharey=True, squeeze=False)
    for c, ax in enumerate(axes[0]):
        for k, r in enumerate(res):
            h = np.asarray(r.per_cycle[c].defect_histogram[: max_defects + 1], float) / r.shots
            ax.bar(x - 0.4 + width * (k + 0.5), h, width, color=f"C{k}", label=names[k])
        if reference is not None and c < len(reference):
            ax.plot([0], [reference[c]], "k*", ms=10, label="paper, defect-free")
        ax.set_title(f"after {c + 1} cycle{'s' if c else ''}")
        ax.set_xlabel("defects")
        ax.set_xticks(x[:: max(1, len(x) // 10)])
    axes[0][0].set_ylabel("probability")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
