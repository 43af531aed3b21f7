"""Behaviour unchanged, value for value: every strategy's trial log against the fixture.

``tests/fixtures/regression_logs.parquet`` holds the logs written by
``tests/fixtures/make_regression_logs.py`` before the package was re-layered (commit e8d3f0d;
the fast engine's rewritten in issue 16, see that script):
every learning strategy x preset x engine x likelihood (and the position-shared model), and the
two baselines, on the paper's scenario with a fixed seed. A refactoring must reproduce each of
them exactly: every time, position, distance, outcome, propensity and policy branch.

Exact holds per CPU class (AVX-512 or AVX2: the vector kernels round differently in the last
bit, and a tie of the flat prior turns that into another decision), so each class has its own
fixture; this machine's is ``make_regression_logs.fixture_path()``. The two fixtures agree to
1e-12 everywhere but in three logs, a test below says which.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fixtures"))
import make_regression_logs as fixture  # noqa: E402

_PATH = fixture.fixture_path()
if _PATH is None:
    pytest.skip(
        f"no regression fixture for this CPU class ({fixture.platform()}): the logs are exact per "
        "class; write one with tests/fixtures/make_regression_logs.py",
        allow_module_level=True,
    )
_REFERENCE = pd.read_parquet(_PATH)


def _plain(frame: pd.DataFrame) -> pd.DataFrame:
    """Categorical columns as plain strings (concatenating logs widens their categories)."""
    return frame.astype(
        {c: str for c in frame.columns if isinstance(frame[c].dtype, pd.CategoricalDtype)}
    )


#: The logs whose values depend on the CPU class: the fitted preset's fast Gaussian learner,
#: where the prior's ties are broken by the last bit (the densities of the first trials' distances;
#: UCB's third distance, between two equal bounds, and all that follows from it).
PLATFORM_DEPENDENT = {
    f"{name}:preset=fitted,engine=fast,likelihood=gaussian"
    for name in ("paper-mixed", "decaying-mixed", "ucb")
}


@pytest.mark.parametrize("platform", sorted(fixture.FIXTURES))
def test_every_fixture_holds_every_case(platform):
    logs = pd.read_parquet(fixture.FIXTURES[platform])
    assert sorted(logs["case"].unique()) == sorted(label for label, _, _ in fixture.cases())


def test_the_platforms_fixtures_agree_but_where_a_tie_is_broken_by_rounding():
    first, second = (pd.read_parquet(fixture.FIXTURES[name]) for name in ("avx512", "avx2"))
    differ = set()
    for label, _, _ in fixture.cases():
        a = _plain(first[first["case"] == label].reset_index(drop=True))
        b = _plain(second[second["case"] == label].reset_index(drop=True))
        assert a.shape == b.shape
        try:
            pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-12, atol=0.0)
        except AssertionError:
            differ.add(label)
    assert differ == PLATFORM_DEPENDENT


@pytest.mark.parametrize(
    ("label", "name", "settings"), fixture.cases(), ids=[c[0] for c in fixture.cases()]
)
def test_trial_log_unchanged(label, name, settings):
    expected = _REFERENCE[_REFERENCE["case"] == label].drop(columns="case").reset_index(drop=True)
    assert len(expected) > 0
    got = fixture.run_case(name, settings)
    pd.testing.assert_frame_equal(_plain(got), _plain(expected), check_exact=True)
