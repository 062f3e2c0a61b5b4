"""Property: OMPL's motion check agrees with the exact collision rule on random paths."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.checks.test_ompl import assert_agree, random_paths
from tweezer_opt.checks.collisions import check_paths
from tweezer_opt.checks.ompl import check_paths_ompl
from tweezer_opt.testing.strategies import layouts_and_occupancies


@given(case=layouts_and_occupancies(), seed=st.integers(0, 2**16))
def test_property_random_paths_agree(case, seed):
    layout, occ = case
    if layout.n_traps < 2:
        return
    paths = random_paths(layout, occ, np.random.default_rng(seed), 8)
    exact = check_paths(layout, occ, paths)
    other = check_paths_ompl(layout, occ, paths)
    assert_agree(layout, exact, other)
