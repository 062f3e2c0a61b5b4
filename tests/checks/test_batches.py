"""The batch-model check on hand-made multi-tone batches.

Layout used throughout: a 4x6 square lattice, 5 um spacing; trap ``r * 6 + c``
is at column ``c``, row ``r``; x = -12.5 + 5 c, y = -7.5 + 5 r.
"""

from __future__ import annotations

import numpy as np
import pytest

from tweezer_opt import Layout, Planner, check_plan, load
from tweezer_opt.checks.batches import BatchViolation, check_batches, plan_batches
from tweezer_opt.errors import InvalidBatchError
from tweezer_opt.models.batch import Batch
from tweezer_opt.models.plan import Plan

X = [-12.5 + 5 * c for c in range(6)]
Y = [-7.5 + 5 * r for r in range(4)]


@pytest.fixture
def grid() -> Layout:
    return Layout.from_lattice("square", 4, 6, target=[0, 1, 6, 7])


def trap(r: int, c: int) -> int:
    return r * 6 + c


def occupancy(*cells: tuple[int, int]) -> np.ndarray:
    occ = np.zeros(24, dtype=bool)
    for r, c in cells:
        occ[trap(r, c)] = True
    return occ


def make_plan(layout, occ, paths, batches) -> Plan:
    return Plan.from_paths(layout, occ, paths, "hand", batches=batches)


def row_path(r: int, c0: int, c1: int) -> list[int]:
    step = 1 if c1 > c0 else -1
    return [trap(r, c) for c in range(c0, c1 + step, step)]


def kinds(report) -> list[str]:
    return [v.kind for v in report.violations]


def test_two_rows_compressed_in_one_batch(grid):
    # rows 0 and 1 both hold atoms in columns 2 and 4: two x-tones x two y-tones
    occ = occupancy((0, 2), (0, 4), (1, 2), (1, 4))
    batch = Batch.build([[X[2], X[4]], [X[0], X[1]]], [[Y[0], Y[1]], [Y[0], Y[1]]], n_moves=4)
    paths = [row_path(0, 2, 0), row_path(0, 4, 1), row_path(1, 2, 0), row_path(1, 4, 1)]
    plan = make_plan(grid, occ, paths, [batch])
    report = check_batches(grid, occ, plan)
    assert report.valid, report.violations
    assert report.all_targets_filled and report.extra == {"n_batches": 1}
    np.testing.assert_array_equal(np.flatnonzero(report.final_occupied), [0, 1, 6, 7])
    # the atom-level moves are valid one at a time too
    assert check_plan(grid, occ, plan).valid


def test_unintended_pickup_is_reported(grid):
    # a third atom sits at an intersection (row 1, column 2): it is picked up too
    occ = occupancy((0, 2), (1, 2))
    batch = Batch.build([[X[2]], [X[0]]], [[Y[0], Y[1]], [Y[0], Y[1]]], n_moves=1)
    plan = make_plan(grid, occ, [row_path(0, 2, 0)], [batch])
    report = check_batches(grid, occ, plan)
    assert kinds(report) == ["moves_mismatch"]
    v = report.first_violation
    assert isinstance(v, BatchViolation) and v.batch_index == 0
    assert trap(1, 2) in v.traps and "unlisted" in v.message


def test_tone_crossing_is_reported(grid):
    occ = occupancy((0, 1), (0, 3))
    batch = Batch.build([[X[1], X[3]], [X[4], X[0]]], [[Y[0]], [Y[0]]], n_moves=2)
    plan = make_plan(grid, occ, [row_path(0, 1, 4), row_path(0, 3, 0)], [batch])
    report = check_batches(grid, occ, plan)
    assert "tone_order" in kinds(report)
    assert "may not cross" in next(v.message for v in report.violations if v.kind == "tone_order")


def test_tone_spacing_is_reported(grid):
    occ = occupancy((0, 2), (0, 3))
    batch = Batch.build([[X[2], X[3]], [X[0], X[1]]], [[Y[0]], [Y[0]]], n_moves=2)
    plan = make_plan(grid, occ, [row_path(0, 2, 0), row_path(0, 3, 1)], [batch])
    assert check_batches(grid, occ, plan).valid  # 5 um apart, minimum 4 um
    report = check_batches(grid, occ, plan, min_tone_spacing_um=6.0)
    assert set(kinds(report)) == {"tone_spacing"}
    assert "closer than the minimum tone spacing 6 um" in report.first_violation.message


def test_release_into_occupied_trap(grid):
    occ = occupancy((0, 2), (0, 0))
    batch = Batch.build([[X[2]], [X[0]]], [[Y[0]], [Y[0]]], n_moves=1)
    plan = make_plan(grid, occ, [[trap(0, 2), trap(0, 0)]], [batch])
    report = check_batches(grid, occ, plan)
    assert kinds(report) == ["destination_occupied"]
    assert report.first_violation.traps == (trap(0, 0),)


def test_empty_tweezer_passing_an_atom(grid):
    # the y-tone of row 1 makes an empty tweezer at (row 1, col 3) that sweeps over
    # the static atom at (row 1, col 2)
    occ = occupancy((0, 3), (1, 2))
    batch = Batch.build([[X[3]], [X[1]]], [[Y[0], Y[1]], [Y[0], Y[1]]], n_moves=1)
    plan = make_plan(grid, occ, [row_path(0, 3, 1)], [batch])
    report = check_batches(grid, occ, plan)
    assert kinds(report) == ["too_close"]
    v = report.first_violation
    assert v.traps == (trap(1, 2),) and v.tweezer == (0, 1) and v.distance_um == pytest.approx(0)
    assert "empty" in v.message


def test_carried_atom_passing_too_close(grid):
    # a diagonal move from (0, 0) to (1, 1) passes 3.54 um from (0, 1) and (1, 0)
    occ = occupancy((0, 0), (0, 1))
    batch = Batch.build([[X[0]], [X[1]]], [[Y[0]], [Y[1]]], n_moves=1)
    plan = make_plan(grid, occ, [[trap(0, 0), trap(1, 1)]], [batch])
    report = check_batches(grid, occ, plan)
    assert kinds(report) == ["too_close"]
    assert report.first_violation.distance_um == pytest.approx(5 / np.sqrt(2))


def test_atom_released_over_no_trap_is_lost(grid):
    occ = occupancy((0, 2))
    batch = Batch.build([[X[2]], [X[2] - 2.5]], [[Y[0]], [Y[0]]], n_moves=0)
    plan = make_plan(grid, occ, [], [batch])
    report = check_batches(grid, occ, plan)
    assert "atom_lost" in kinds(report)
    assert "over no trap: it is lost" in next(
        v.message for v in report.violations if v.kind == "atom_lost"
    )
    assert report.final_occupied.sum() == 0


def test_intersection_off_trap_picks_nothing(grid):
    # an x-tone between columns: its tweezers are over no trap and pick nothing;
    # the batch is fine as long as they keep the passing distance
    occ = occupancy((0, 0))
    batch = Batch.build([[X[2] + 2.5], [X[3] + 2.5]], [[Y[2]], [Y[2]]], n_moves=0)
    # 2.5 um from traps (2, 2), (2, 3): too close, but those traps are empty
    report = check_batches(grid, occ, make_plan(grid, occ, [], [batch]))
    assert report.valid and report.final_occupied.sum() == 1


def test_move_count_must_match(grid):
    occ = occupancy((0, 2))
    batch = Batch.build([[X[2]], [X[0]]], [[Y[0]], [Y[0]]], n_moves=1)
    plan = make_plan(grid, occ, [row_path(0, 2, 0), row_path(0, 0, 1)], [batch])
    report = check_batches(grid, occ, plan)
    assert kinds(report) == ["moves_mismatch"]
    assert "account for 1 moves but the plan has 2" in report.first_violation.message


def test_moves_must_be_those_the_batch_performs(grid):
    occ = occupancy((0, 2))
    batch = Batch.build([[X[2]], [X[0]]], [[Y[0]], [Y[0]]], n_moves=1)
    plan = make_plan(grid, occ, [row_path(0, 2, 1)], [batch])
    assert kinds(check_batches(grid, occ, plan)) == ["moves_mismatch"]


def test_sequential_plan_is_checked_as_single_tone_batches(grid):
    occ = load(grid, seed=4)
    plan = Planner(grid, "lsap2").plan(occ)
    assert plan.batches is None
    batches = plan_batches(grid, plan)
    assert len(batches) == plan.n_moves and all(b.shape == (1, 1) for b in batches)
    report = check_batches(grid, occ, plan)
    assert report.valid
    np.testing.assert_array_equal(report.final_occupied, check_plan(grid, occ, plan).final_occupied)


def test_bad_spacing_argument(grid):
    occ = occupancy((0, 2))
    plan = make_plan(grid, occ, [], [])
    with pytest.raises(InvalidBatchError, match="min_tone_spacing_um must be a positive"):
        check_batches(grid, occ, plan, min_tone_spacing_um=0.0)


def test_tone_faults_lists_order_then_spacing_per_axis() -> None:
    from tweezer_opt.checks.batches import tone_faults

    x = np.array([[0.0, 5.0, 7.0], [0.0, -1.0, 10.0]])  # waypoint 0: 2 um gap; 1: crossed
    y = np.array([[0.0, 4.0], [0.0, 4.0 * (1 - 1e-12)]])  # within the rounding slack
    faults = tone_faults(x, y, 4.0)
    assert [(f.kind, f.axis, f.waypoint, f.tone) for f in faults] == [
        ("tone_order", "x", 1, 0),
        ("tone_spacing", "x", 0, 1),
    ]
    assert faults[0].gap_um == -1.0 and faults[1].gap_um == 2.0
    assert tone_faults(x[:, :1], y[:, :1], 4.0) == []
