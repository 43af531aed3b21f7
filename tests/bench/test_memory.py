"""Resident memory does not grow with the replicates run one after another in one process.

Issue "Reliability", item 6: 300 replicates, one per ``simulate`` call, each strategy built from
its label as a study worker builds it (:func:`engage.bench.memory.memory_profile`), RSS read after
``gc.collect()`` every 10 replicates. The bound: the RSS after replicate 300 within
:data:`MAX_GROWTH_MB` of the RSS after replicate 10, and the least-squares slope below
:data:`MAX_SLOPE_KB` per replicate. Without a leak both stay near 0 (measured: +0.1 to +0.4 MB,
about 1 KB per replicate: the allocator's pools); a leak of 100 KB per replicate -- less than one
surrogate kept alive (the fast engine's paper-preset posteriors of 3 models are ~120 KB) -- gives
+28 MB and a slope of 100: :func:`test_the_bound_catches_a_leak_of_one_strategy_per_replicate`
shows the check failing on such a leak.

The default suite runs ``paper-mixed`` (the paper preset) on the fast and on the exact engine at
a tenth of the paper world's arrival rate (about 8 people a day: the same code paths -- strategy,
surrogate start, observe, predict, trial log -- at a fraction of the cost; 300 full paper days
take 90 s on the fast engine alone). The ``slow`` test adds GP-UCB (BoTorch's
``UpperConfidenceBound`` at every decision); the ``soak`` tests (``make test-soak``, beyond the
suite's budget) the fitted preset's refits on both engines (the exact one through BoTorch's
``fit_gpytorch_mll``) and 300 full paper days. ``python -m engage.bench.memory`` measures
all of them at full scale.
"""

from __future__ import annotations

import pytest

import engage.bench.memory
from engage.bench.memory import memory_profile, memory_summary

#: Largest RSS growth from replicate 10 to replicate 300 (MB).
MAX_GROWTH_MB = 8.0
#: Largest least-squares RSS slope (KB per replicate): 8 MB over 290 replicates is 28 KB.
MAX_SLOPE_KB = 28.0


def assert_no_growth(summary) -> None:
    for row in summary.itertuples():
        assert row.replicates == 300
        assert row.growth_mb < MAX_GROWTH_MB, (
            f"{row.label}: RSS grew {row.growth_mb:.1f} MB from replicate 10 to 300"
        )
        assert row.slope_kb_per_replicate < MAX_SLOPE_KB, (
            f"{row.label}: RSS grows {row.slope_kb_per_replicate:.1f} KB per replicate"
        )


def test_300_replicates_in_one_process_do_not_grow_the_memory():
    """``paper-mixed`` (the paper preset) on the fast and on the exact engine."""
    labels = ["paper-mixed", "paper-mixed:engine=exact"]
    profile = memory_profile(labels, 300, arrival_scale=0.1)
    summary = memory_summary(profile)
    print(summary.to_string(index=False))
    assert summary["label"].tolist() == labels
    assert (summary["trials_per_replicate"] > 5).all()  # people did come
    assert len(profile) == 2 * 30
    assert_no_growth(summary)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("label", "arrival_scale"),
    [
        # refits at the end of every day: the weight-space Newton fit (40 s; make test-soak)
        pytest.param("paper-mixed:preset=fitted,min_trials_to_fit=2", 0.1, marks=pytest.mark.soak),
        # BoTorch's fit_gpytorch_mll on GPyTorch models, about one fit a replicate (72-104 s;
        # make test-soak)
        pytest.param(
            "paper-mixed:preset=fitted,engine=exact,min_trials_to_fit=4",
            0.1,
            marks=pytest.mark.soak,
        ),
        # BoTorch's UpperConfidenceBound on the SurrogateModel at every decision (20 s)
        ("ucb:preset=paper", 0.1),
        # full paper days: 82 trials a replicate (86 s; make test-soak)
        pytest.param("paper-mixed", 1.0, marks=pytest.mark.soak),
    ],
)
def test_300_replicates_of_the_other_paths_do_not_grow_the_memory(label, arrival_scale):
    summary = memory_summary(memory_profile([label], 300, arrival_scale=arrival_scale))
    print(summary.to_string(index=False))
    assert_no_growth(summary)


def test_the_bound_catches_a_leak_of_one_strategy_per_replicate(monkeypatch):
    """The same measurement fails when every replicate's strategy (and so its surrogate, ~120 KB
    on the fast engine) is kept alive, as a cache or a log that holds on to it would."""
    kept = []
    simulate = engage.bench.memory.simulate

    def leaky_simulate(scenario, strategy, *args, **kwargs):
        kept.append(strategy)
        return simulate(scenario, strategy, *args, **kwargs)

    monkeypatch.setattr(engage.bench.memory, "simulate", leaky_simulate)
    summary = memory_summary(memory_profile(["paper-mixed"], 60, arrival_scale=0.05))
    row = summary.iloc[0]
    print(summary.to_string(index=False))
    assert len(kept) == 60
    assert row["slope_kb_per_replicate"] > MAX_SLOPE_KB
    assert row["growth_mb"] > 50 * MAX_SLOPE_KB / 1024  # 50 replicates at the slope bound


def test_the_profile_freezes_what_came_before_and_leaves_the_collector_as_it_was():
    """Collections skip the objects that existed before the first replicate (a full collection
    over every loaded module costs 0.2-0.4 s a reading), and only for the profile's duration; a
    caller's own frozen objects are left frozen."""
    import gc

    seen = []
    collect = engage.bench.memory.gc.collect

    def counting_collect(*args):
        seen.append(gc.get_freeze_count())
        return collect(*args)

    def profile():
        return memory_profile(["random"], 2, every=1, arrival_scale=0.05)

    assert gc.get_freeze_count() == 0
    try:
        engage.bench.memory.gc.collect = counting_collect
        assert len(profile()) == 2
        assert seen[0] == 0 and all(count > 0 for count in seen[1:])  # the readings' collections
        assert gc.get_freeze_count() == 0
        seen.clear()
        gc.freeze()  # the caller froze its own objects: they stay frozen, nothing more is
        frozen = gc.get_freeze_count()
        profile()
        # not frozen again (that would add the profile's own objects); freed ones leave
        assert seen and all(0 < count <= frozen for count in seen)
        assert 0 < gc.get_freeze_count() <= frozen
    finally:
        engage.bench.memory.gc.collect = collect
        gc.unfreeze()
