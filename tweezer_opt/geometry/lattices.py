"""Lattice site generators: square, triangular, honeycomb and kagome.

Every generator lays out ``rows x cols`` unit cells, with alternate cell rows
shifted by half a cell so that the patch stays rectangular, and numbers the sites
row-major over cells (row, then column) and then by basis site within the cell.
Positions are in micrometres and centred on the origin (the middle of the bounding
box). ``spacing_um`` is always the nearest-neighbour distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from tweezer_opt.errors import InvalidLayoutError

__all__ = ["LatticeKind", "LatticeSites", "lattice_sites"]

LatticeKind = Literal["square", "triangular", "honeycomb", "kagome"]
LATTICE_KINDS: tuple[str, ...] = get_args(LatticeKind)

_SQRT3 = float(np.sqrt(3.0))


@dataclass(frozen=True)
class LatticeSites:
    """Sites of a finite lattice patch.

    Attributes:
        kind: Lattice kind.
        spacing_um: Nearest-neighbour distance in micrometres.
        positions_um: (M, 2) site positions.
        cell: (M, 2) integer (row, col) of each site's unit cell.
        basis: (M,) index of the site within its unit cell.
    """

    kind: str
    spacing_um: float
    positions_um: np.ndarray
    cell: np.ndarray
    basis: np.ndarray


def _cell_geometry(kind: str, a: float) -> tuple[float, float, np.ndarray]:
    """Return (cell width, row height, basis offsets) for a lattice kind."""
    if kind == "square":
        return a, a, np.array([[0.0, 0.0]])
    if kind == "triangular":
        return a, a * _SQRT3 / 2, np.array([[0.0, 0.0]])
    if kind == "honeycomb":
        return _SQRT3 * a, 1.5 * a, np.array([[0.0, 0.0], [0.0, a]])
    if kind == "kagome":
        return 2 * a, _SQRT3 * a, np.array([[0.0, 0.0], [a, 0.0], [a / 2, a * _SQRT3 / 2]])
    raise InvalidLayoutError(
        f"unknown lattice kind {kind!r}; expected one of {', '.join(LATTICE_KINDS)}"
    )


def lattice_sites(kind: str, rows: int, cols: int, spacing_um: float = 5.0) -> LatticeSites:
    """Generate the sites of a ``rows x cols`` patch of unit cells.

    Args:
        kind: ``"square"``, ``"triangular"``, ``"honeycomb"`` or ``"kagome"``.
        rows: Number of cell rows (>= 1).
        cols: Number of cell columns (>= 1).
        spacing_um: Nearest-neighbour distance in micrometres (> 0).

    Returns:
        The sites, numbered row-major over cells, then by basis site.

    Raises:
        InvalidLayoutError: For an unknown kind, a non-positive size or spacing.
    """
    if isinstance(rows, bool) or not isinstance(rows, int | np.integer) or rows < 1:
        raise InvalidLayoutError(f"rows must be a positive integer, got {rows!r}")
    if isinstance(cols, bool) or not isinstance(cols, int | np.integer) or cols < 1:
        raise InvalidLayoutError(f"cols must be a positive integer, got {cols!r}")
    given = spacing_um
    try:
        spacing_um = float(spacing_um)
    except (TypeError, ValueError):
        spacing_um = float("nan")
    if not np.isfinite(spacing_um) or spacing_um <= 0:
        raise InvalidLayoutError(f"spacing_um must be a positive number, got {given!r}")
    width, height, basis = _cell_geometry(kind, float(spacing_um))
    shifted = kind != "square"
    rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    r, c = rr.ravel(), cc.ravel()
    origin = np.column_stack(
        [(c + (0.5 * (r % 2) if shifted else 0.0)) * width, r * height]
    ).astype(np.float64)
    nb = len(basis)
    positions = (origin[:, None, :] + basis[None, :, :]).reshape(-1, 2)
    positions -= (positions.min(axis=0) + positions.max(axis=0)) / 2
    positions[np.abs(positions) < 1e-12] = 0.0
    cell = np.repeat(np.column_stack([r, c]), nb, axis=0).astype(np.int64)
    basis_index = np.tile(np.arange(nb, dtype=np.int64), rows * cols)
    return LatticeSites(str(kind), float(spacing_um), positions, cell, basis_index)
