"""Property: Voronoi reservoirs of random Poisson-disk targets keep the safety distance."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from tests.geometry.test_reservoir import min_distance_from, poisson_targets
from tweezer_opt import Layout
from tweezer_opt.errors import UnreachableTargetWarning
from tweezer_opt.geometry.graph import MoveGraph, candidate_edges, prune_edges, unreachable_targets


@settings(max_examples=6, deadline=None)
@given(
    n=st.integers(60, 200),
    radius=st.floats(4.0, 8.0),
    safety=st.sampled_from([4.0, 4.5, 6.0]),
    seed=st.integers(0, 2**16),
)
def test_random_poisson_disk_property(n, radius, safety, seed):
    pts = poisson_targets(n, radius, seed)
    layout = Layout.from_targets(pts, safety_distance_um=safety)
    assert len(layout.reservoir) >= len(pts)
    assert min_distance_from(layout.positions_um, layout.reservoir) >= safety * (1 - 1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTargetWarning)
        graph = MoveGraph.from_layout(layout)
    lost = unreachable_targets(layout.n_traps, graph.edges, layout.targets, layout.reservoir)
    # Targets packed at the passing distance can enclose one target, or a small pocket
    # of targets, completely: no edge among the targets leads out of the pocket and
    # its cells have no room, so nothing can help. Every lost target must be in such
    # a pocket: its component of the targets-only graph is lost as a whole.
    alone = candidate_edges(pts, None)
    alone = alone[prune_edges(pts, alone, 4.0)]
    n_t = len(pts)
    adjacency = csr_matrix((np.ones(len(alone)), (alone[:, 0], alone[:, 1])), shape=(n_t, n_t))
    _, pocket = connected_components(adjacency, directed=False)
    lost_set = set(int(t) for t in lost)
    for t in lost_set:
        members = set(np.flatnonzero(pocket == pocket[t]).tolist())
        assert members <= lost_set, f"target {t} is cut off but its target neighbours are not"
