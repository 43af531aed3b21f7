"""What one trial costs on each GP update path, measured side by side in one run.

For one GP with the paper's hyperparameters, at ``n`` = 100, 400, 1600 existing trials, one step
is "add one trial, then predict mean and variance on 51 test distances at the current time". The
paths measured side by side:

- **GPyTorch rebuild** -- a new ``ExactGP`` on all ``n + 1`` trials, then predict (exact Cholesky
  settings, :func:`engage.surrogates.reference.exact_settings`);
- **BoTorch condition_on_observations** -- a ``SingleTaskGP`` conditioned on the new trial (chained
  from step to step, as a sequential loop would), then ``posterior``;
- **exact incremental** -- :class:`~engage.surrogates.ExactIncrementalGP`, one Cholesky row
  appended, grid prediction by the additive-kernel trick;
- **fast (HSGP)** -- :class:`~engage.surrogates.HilbertGP` with
  :data:`~engage.surrogates.PAPER_BASIS`, one replicate; and per replicate when 300
  replicates advance together (the way studies run it), with the paper basis and with
  :data:`~engage.surrogates.FITTED_BASIS` (the ``fitted`` preset's).

Each number is the median over ``repeats`` consecutive steps after a warm-up; ratios are to the
rebuild measured in the same run. Run with one thread per process (``make bench`` sets it).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["BenchRow", "bench_update_paths", "format_table"]

GRID_POINTS = 51


@dataclass(frozen=True)
class BenchRow:
    """One measured path at one ``n``: median seconds per step."""

    path: str
    n: int
    seconds: float


def _data(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack([rng.uniform(0, 12, n), rng.uniform(0, 5, n)])
    p = 0.9 * np.exp(-0.5 * ((x[:, 0] - 6) / 2) ** 2 - 0.5 * ((x[:, 1] - 2.5) / 1.5) ** 2)
    return x, (rng.random(n) < p).astype(float)


def _median_time(step: Callable[[int], None], repeats: int, warmup: int = 1) -> float:
    for i in range(warmup):
        step(i)
    times = []
    for i in range(warmup, warmup + repeats):
        start = time.perf_counter()
        step(i)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_update_paths(
    sizes: Sequence[int] = (100, 400, 1600), repeats: int = 5, seed: int = 0
) -> list[BenchRow]:
    """Measure every path at every ``n``; see the module docstring."""
    from engage.surrogates import FITTED_BASIS, PAPER_BASIS, HilbertGP
    from engage.surrogates import PAPER_HYPERPARAMETERS as HP

    rng = np.random.default_rng(seed)
    grid = np.linspace(0.0, 5.0, GRID_POINTS)
    rows: list[BenchRow] = []
    for n in sizes:
        x, y = _data(n + repeats + 2, rng)
        rows += _bench_size(n, x, y, grid, repeats)

    # the fast engine's cost does not depend on n: measure it once, batched over 300 replicates,
    # with the paper preset's basis and the fitted preset's (sized for the whole fitting box)
    batch = 300
    active = np.ones(batch, dtype=bool)
    for name, basis in (("paper basis", PAPER_BASIS), ("fitted basis", FITTED_BASIS)):
        hsgp = HilbertGP(HP, basis=basis)
        hsgp.start(batch, 3, (0.0, 12.0), (0.0, 5.0))

        def batched(i: int, hsgp: HilbertGP = hsgp) -> None:
            pos = rng.integers(0, 3, batch)
            t = rng.uniform(0, 12, batch)
            y_new = rng.integers(0, 2, batch).astype(float)
            hsgp.observe(pos, t, rng.uniform(0, 5, batch), y_new, active)
            hsgp.predict_grid(t, grid)

        per_step = _median_time(batched, max(repeats, 20), warmup=3)
        label = f"fast HSGP, {name} M = {basis.n_features}, per replicate of {batch}"
        rows += [BenchRow(label, n, per_step / batch) for n in sizes]
    return rows


def _bench_size(
    n: int, x: np.ndarray, y: np.ndarray, grid: np.ndarray, repeats: int
) -> list[BenchRow]:
    """All single-GP paths at one ``n`` (trials ``0..n-1`` present, ``n + i`` added at step i)."""
    import torch
    from botorch.models import SingleTaskGP

    from engage.surrogates import PAPER_BASIS, ExactIncrementalGP, HilbertGP
    from engage.surrogates import PAPER_HYPERPARAMETERS as HP
    from engage.surrogates.reference import (
        PARAMETER_NAMES,
        exact_settings,
        reference_model,
        reference_predict,
    )

    def test(i: int) -> np.ndarray:
        return np.column_stack([np.full(GRID_POINTS, x[n + i, 0]), grid])

    def rebuild(i: int) -> None:
        reference_predict(x[: n + i + 1], y[: n + i + 1], HP, test(i))

    rows = [BenchRow("GPyTorch rebuild", n, _median_time(rebuild, repeats))]

    base = reference_model(x[:n], y[:n], HP)
    model = SingleTaskGP(
        torch.as_tensor(x[:n]),
        torch.as_tensor(y[:n, None]),
        likelihood=base.likelihood,
        covar_module=base.covar_module,
        mean_module=base.mean_module,
        outcome_transform=None,
    )
    model.initialize(  # type: ignore[operator]  # untyped gpytorch: Module.__getattr__ hides it
        **{k: torch.tensor(getattr(HP, f), dtype=torch.float64) for f, k in PARAMETER_NAMES.items()}
    )
    model.eval()
    state: dict[str, Any] = {"model": model}  # then a conditioned model
    with exact_settings():
        model.posterior(torch.as_tensor(test(0)))  # caches needed before conditioning

    def condition(i: int) -> None:
        k = n + i
        with exact_settings(), torch.no_grad():
            new = state["model"].condition_on_observations(
                torch.as_tensor(x[k : k + 1]), torch.as_tensor(y[k : k + 1, None])
            )
            posterior = new.posterior(torch.as_tensor(test(i)))
            _ = posterior.mean, posterior.variance  # force evaluation
        state["model"] = new

    rows.append(BenchRow("BoTorch condition_on_observations", n, _median_time(condition, repeats)))

    one = np.ones(1, dtype=bool)
    zero = np.zeros(1, dtype=np.int64)
    for label, surrogate in (
        ("exact incremental (engage)", ExactIncrementalGP(HP)),
        ("fast HSGP, 1 replicate (engage)", HilbertGP(HP, basis=PAPER_BASIS)),
    ):
        surrogate.start(1, 1, (0.0, 12.0), (0.0, 5.0))
        for j in range(n):
            surrogate.observe(zero, x[j : j + 1, 0], x[j : j + 1, 1], y[j : j + 1], one)
        surrogate.predict_grid(x[n : n + 1, 0], grid)

        def step(i: int, s=surrogate) -> None:
            k = n + i
            s.observe(zero, x[k : k + 1, 0], x[k : k + 1, 1], y[k : k + 1], one)
            s.predict_grid(x[k : k + 1, 0], grid)

        rows.append(BenchRow(label, n, _median_time(step, repeats)))
    return rows


def format_table(rows: Sequence[BenchRow]) -> str:
    """A Markdown table: one line per path, ms per step at each n, and the ratio to the rebuild."""
    sizes = sorted({r.n for r in rows})
    paths = list(dict.fromkeys(r.path for r in rows))
    cost = {(r.path, r.n): r.seconds for r in rows}
    header = "| path (one trial + 51-point prediction) | " + " | ".join(
        f"n={n} ms (× faster than rebuild)" for n in sizes
    )
    lines = [header + " |", "|---" * (len(sizes) + 1) + "|"]
    for path in paths:
        cells = []
        for n in sizes:
            seconds = cost[(path, n)]
            ratio = cost[("GPyTorch rebuild", n)] / seconds
            cells.append(
                f"{1e3 * seconds:.3f} ({ratio:.0f}×)"
                if ratio >= 1.5
                else f"{1e3 * seconds:.3f} ({ratio:.2f}×)"
            )
        lines.append(f"| {path} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
