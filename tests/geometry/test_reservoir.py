"""Reservoir generation for arbitrary target arrays (Voronoi cells + periphery)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.stats import qmc

from tweezer_opt import Layout, Planner, check_plan, load
from tweezer_opt.errors import InvalidLayoutError, UnreachableTargetWarning
from tweezer_opt.geometry.graph import (
    MoveGraph,
    unreachable_targets,
)
from tweezer_opt.geometry.reservoir import generate_reservoir


def poisson_targets(n: int, radius_um: float, seed: int) -> np.ndarray:
    """Up to ``n`` Poisson-disk points at least ``radius_um`` apart."""
    side = np.sqrt(n) * radius_um * 1.6
    return qmc.PoissonDisk(d=2, radius=radius_um / side, seed=seed).random(n) * side


def min_distance_from(points: np.ndarray, index: np.ndarray) -> float:
    """Least distance from any trap in ``index`` to any other trap."""
    d, _ = cKDTree(points).query(points[index], k=2)
    return float(d[:, 1].min())


# (61, 4.5, 18): a clear target-target edge kept out of the Delaunay triangulation by a
# reservoir trap in its diametral circle left target 5 cut off (found by hypothesis)
CASES = [(60, 5.0, 0), (90, 4.0, 1), (140, 6.0, 2), (200, 4.5, 3), (200, 8.0, 4), (61, 4.5, 18)]


@pytest.mark.parametrize(("n", "radius", "seed"), CASES)
def test_random_targets_keep_safety_ratio_and_reachability(n, radius, seed):
    pts = poisson_targets(n, radius, seed)
    layout = Layout.from_targets(pts, safety_distance_um=4.0, min_passing_distance_um=4.0)
    n_t = len(pts)
    np.testing.assert_array_equal(layout.targets, np.arange(n_t))
    np.testing.assert_allclose(layout.positions_um[:n_t], pts)
    assert len(layout.reservoir) >= n_t
    assert min_distance_from(layout.positions_um, layout.reservoir) >= 4.0 * (1 - 1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnreachableTargetWarning)
        graph = MoveGraph.from_layout(layout)
    lost = unreachable_targets(layout.n_traps, graph.edges, layout.targets, layout.reservoir)
    assert lost.size == 0
    # and no target is cut off in a small pocket: all share the largest component
    _, label = connected_components(graph.adjacency, directed=False)
    assert len(set(label[layout.targets])) == 1
    # and no reservoir trap is wasted in a pocket without targets
    assert set(label[layout.reservoir]) <= set(label[layout.targets])


def test_json_round_trip_keeps_the_generated_layout():
    layout = Layout.from_targets(poisson_targets(60, 5.0, 2), name="poisson")
    again = Layout.from_json(layout.to_json())
    assert again == layout
    assert again.lattice is None


def test_safety_larger_than_passing_and_ratio_option():
    pts = poisson_targets(80, 6.0, 7)
    result = generate_reservoir(pts, safety_distance_um=5.5, reservoir_ratio=1.5)
    n = len(pts)
    assert len(result.positions_um) - n >= np.ceil(1.5 * n)
    assert min_distance_from(result.positions_um, np.arange(n, len(result.positions_um))) >= 5.5 * (
        1 - 1e-9
    )
    assert result.n_cell + result.n_periphery == len(result.positions_um) - n


def test_sparse_targets_get_one_trap_per_cell_next_to_them():
    pts = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 20.0], [20.0, 20.0], [10.0, 10.0]])
    result = generate_reservoir(pts)
    assert result.n_cell == 5 and result.n_periphery == 0
    res = result.positions_um[5:]
    # as close as the safety distance allows: on the innermost ring
    d = np.hypot(*(res - pts[result.cell_owner]).T)
    np.testing.assert_allclose(d, 4.0)
    # and in the owner's Voronoi cell
    _, nearest = cKDTree(pts).query(res)
    np.testing.assert_array_equal(nearest, result.cell_owner)


def test_compact_square_fills_up_at_the_periphery():
    pts = np.array([(x, y) for x in range(10) for y in range(10)], dtype=float) * 5.0
    result = generate_reservoir(pts)
    # 5 um cells have no room at 4 um: only the open cells of the border get a trap
    owners = pts[result.cell_owner[result.cell_owner >= 0]]
    on_border = (owners == 0).any(axis=1) | (owners == 45).any(axis=1)
    assert result.n_cell == 36 and on_border.all()
    assert result.n_periphery == 64
    layout = Layout.from_targets(pts)
    planner = Planner(layout, "lsap2")
    occ = load(layout, 0.6, seed=3)
    plan = planner.plan(occ)
    assert check_plan(layout, occ, plan).valid
    assert plan.status == "complete"


def test_deterministic_and_zero_ratio():
    pts = poisson_targets(60, 5.0, 11)
    a = generate_reservoir(pts)
    b = generate_reservoir(pts)
    np.testing.assert_array_equal(a.positions_um, b.positions_um)
    c = generate_reservoir(pts, reservoir_ratio=0.0)
    assert c.n_periphery == 0


def test_single_and_collinear_targets():
    one = Layout.from_targets([[0.0, 0.0]])
    assert one.n_targets == 1 and len(one.reservoir) >= 1
    line = Layout.from_targets([[0.0, 0.0], [6.0, 0.0], [12.0, 0.0], [18.0, 0.0]])
    assert len(line.reservoir) >= 4


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target_positions_um": [[0, 0], [3, 0]]}, r"targets 0 and 1 are 3 um apart"),
        ({"target_positions_um": [[0, 0, 0]]}, r"shape \(N, 2\)"),
        ({"target_positions_um": [[0, np.nan]]}, r"non-finite coordinates at target 0"),
        ({"target_positions_um": "abc"}, r"\(N, 2\) array of numbers"),
        ({"target_positions_um": [[0, 0]], "safety_distance_um": 0}, r"safety_distance_um"),
        ({"target_positions_um": [[0, 0]], "min_passing_distance_um": -1}, r"min_passing"),
        ({"target_positions_um": [[0, 0]], "reservoir_ratio": -0.5}, r"reservoir_ratio"),
        ({"target_positions_um": [[0, 0]], "reservoir_ratio": "x"}, r"reservoir_ratio"),
        (
            {"target_positions_um": [[0, 0]], "periphery_spacing_um": 3.0},
            r"periphery_spacing_um=3 is below",
        ),
    ],
)
def test_errors(kwargs, match):
    with pytest.raises(InvalidLayoutError, match=match):
        Layout.from_targets(**kwargs)


def test_unreachable_targets_warn_with_their_indices():
    # a triangular patch at the passing distance has no allowed edge at all
    rows = [(x + 0.5 * (r % 2), r * np.sqrt(3) / 2) for r in range(3) for x in range(3)]
    pts = np.array(rows) * 4.0
    layout = Layout.from_targets(pts)
    with pytest.warns(UnreachableTargetWarning, match=r"2 target\(s\) cannot be reached.*: 3, 4"):
        MoveGraph.from_layout(layout)
