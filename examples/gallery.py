"""Gallery of arbitrary structures (the paper's Fig. 9), drawn and planned by every solver.

Usage::

    nice -n 10 python examples/gallery.py [--out docs] [--repeat 5]

For each structure: the target array, the generated reservoir
(:meth:`tweezer_opt.Layout.from_targets`) with the allowed edges of the move
graph, one random loading and the assembled result. Every registered solver
plans the same loading; the table in ``docs/gallery.md`` lists moves, path
length and per-shot compute time, and whether the plan passes both the exact
collision check and the OMPL check. Writes ``docs/gallery.md`` and
``docs/gallery/*.png``.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from tweezer_opt import Layout, Planner, available_solvers, check_plan, get_solver
from tweezer_opt.errors import NotCompactError, TweezerOptError, UnreachableTargetWarning
from tweezer_opt.geometry.graph import MoveGraph
from tweezer_opt.geometry.image import targets_from_image
from tweezer_opt.simulate.loading import load
from tweezer_opt.simulate.losses import LossModel
from tweezer_opt.simulate.montecarlo import MonteCarloResult, monte_carlo

SQRT3 = np.sqrt(3.0)
A_UM = 5.0  # lattice spacing of the structures
FILL = 0.55  # loading probability (the paper: 50 to 60 %)
LOSS = LossModel(fill_fraction=FILL)
LOSS_TEXT = (
    f"move success {LOSS.p_move:g}, vacuum lifetime {LOSS.tau_vac_s:g} s, "
    f"imaging survival {LOSS.imaging_survival:g}"
)


# ---------------------------------------------------------------- structures
def compact_square() -> np.ndarray:
    """10 x 10 square array, 5 um spacing (N = 100)."""
    i, j = np.meshgrid(np.arange(10), np.arange(10), indexing="ij")
    return np.column_stack([i.ravel(), j.ravel()]) * A_UM


def arbitrary_14() -> np.ndarray:
    """A 14-atom irregular pattern in the spirit of the paper's Sec. V example."""
    return np.array(
        [
            [0.0, 0.0],
            [6.0, 1.5],
            [12.5, 0.5],
            [18.0, 3.0],
            [2.5, 7.0],
            [9.0, 7.5],
            [15.5, 9.0],
            [21.0, 9.5],
            [0.5, 13.5],
            [6.5, 14.0],
            [11.0, 17.5],
            [17.5, 15.5],
            [4.0, 20.5],
            [14.0, 23.0],
        ]
    )


def edge_dislocation() -> np.ndarray:
    """Square lattice with an extra half row of atoms (N = 39).

    Three rows of 7 atoms sit above three rows of 6; the rows next to the core
    are squeezed (above) and stretched (below) so that the lattice planes bend
    around the dislocation core, as in an elastic edge dislocation.
    """
    rows = []
    for k, squeeze in enumerate((0.85, 0.9, 0.95)):  # above the core, 7 atoms
        x = (np.arange(7) - 3) * A_UM * squeeze
        rows.append(np.column_stack([x, np.full(7, (k + 0.5) * A_UM)]))
    for k, stretch in enumerate((1.1, 1.05, 1.0)):  # below the core, 6 atoms
        x = (np.arange(6) - 2.5) * A_UM * stretch
        rows.append(np.column_stack([x, np.full(6, -(k + 0.5) * A_UM)]))
    return np.vstack(rows)


def grain_boundary() -> np.ndarray:
    """Square lattice (7 x 6) meeting a triangular lattice (7 x 7) (N = 91)."""
    i, j = np.meshgrid(np.arange(6), np.arange(7), indexing="ij")
    square = np.column_stack([i.ravel() * A_UM, (j.ravel() - 3) * A_UM])
    r, c = np.meshgrid(np.arange(7), np.arange(7), indexing="ij")
    tri = np.column_stack(
        [(c.ravel() + 0.5 * (r.ravel() % 2)) * A_UM, (r.ravel() - 3) * A_UM * SQRT3 / 2]
    )
    tri[:, 0] += square[:, 0].max() + A_UM
    return np.vstack([square, tri])


def triangular_patch() -> np.ndarray:
    """Triangular lattice, 9 rows x 12 columns, 5 um spacing (N = 108)."""
    r, c = np.meshgrid(np.arange(9), np.arange(12), indexing="ij")
    return np.column_stack(
        [(c.ravel() + 0.5 * (r.ravel() % 2)) * A_UM, r.ravel() * A_UM * SQRT3 / 2]
    )


def smiley_image(size: int = 120) -> np.ndarray:
    """A grayscale smiley drawn with numpy (dark on white), values in [0, 1]."""
    yy, xx = (np.mgrid[:size, :size] + 0.5) / size * 2 - 1  # [-1, 1], y down
    r = np.hypot(xx, yy)
    face = (r > 0.78) & (r < 0.95)
    eyes = (np.hypot(xx + 0.33, yy + 0.3) < 0.13) | (np.hypot(xx - 0.33, yy + 0.3) < 0.13)
    mouth_r = np.hypot(xx, yy + 0.05)
    mouth = (mouth_r > 0.45) & (mouth_r < 0.6) & (yy > 0.2)
    img = np.ones((size, size))
    img[face | eyes | mouth] = 0.15
    return img


def picture() -> np.ndarray:
    """Targets from the smiley image, downsampled to at most 110 targets."""
    return targets_from_image(smiley_image(), spacing_um=A_UM, max_targets=110)


@dataclass
class Structure:
    slug: str
    title: str
    targets_um: np.ndarray


STRUCTURES = [
    Structure("compact_square", "Compact square (N = 100)", compact_square()),
    Structure("arbitrary_14", "Arbitrary 14-atom pattern (N = 14)", arbitrary_14()),
    Structure("edge_dislocation", "Edge dislocation in a square lattice", edge_dislocation()),
    Structure("grain_boundary", "Grain boundary, square | triangular", grain_boundary()),
    Structure("triangular_patch", "Triangular patch (N = 108)", triangular_patch()),
    Structure("picture", "A picture from an image", picture()),
]


# ------------------------------------------------------------------ planning
@dataclass
class Row:
    solver: str
    moves: str
    distance: str
    time_ms: str
    status: str
    valid: str


def first_full_loading(layout: Layout, seed0: int = 0) -> tuple[np.ndarray, int]:
    """The first seeded loading with at least N atoms (so that assembly can complete)."""
    for seed in range(seed0, seed0 + 1000):
        occ = load(layout, FILL, seed=seed)
        if occ.sum() >= layout.n_targets:
            return occ, seed
    raise RuntimeError("no loading with enough atoms")


def run_solvers(layout: Layout, occ: np.ndarray, repeat: int) -> tuple[list[Row], dict]:
    rows: list[Row] = []
    plans = {}
    for name in available_solvers():
        cls = get_solver(name)
        limit = cls.capabilities.max_traps
        if limit is not None and layout.n_traps > limit:
            rows.append(Row(name, "-", "-", "-", f"skipped (M={layout.n_traps} > {limit})", "-"))
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UnreachableTargetWarning)
                planner = Planner(layout, name)
        except NotCompactError:
            rows.append(Row(name, "-", "-", "-", "n/a (compact targets only)", "-"))
            continue
        except TweezerOptError as exc:
            rows.append(Row(name, "-", "-", "-", f"refused: {exc}", "-"))
            continue
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            plan = planner.plan(occ)
            times.append(time.perf_counter() - t0)
        report = check_plan(layout, occ, plan, ompl=True)
        valid = "yes" if report.valid and report.extra["ompl_valid"] else "NO"
        rows.append(
            Row(
                name,
                str(plan.n_moves),
                f"{plan.total_distance_um:.0f}",
                f"{np.median(times) * 1e3:.2f}",
                plan.status,
                valid,
            )
        )
        plans[name] = plan
    return rows, plans


# ------------------------------------------------------------------- drawing
def draw(
    structure: Structure,
    layout: Layout,
    graph: MoveGraph,
    occ: np.ndarray,
    plan,
    solver: str,
    mc: MonteCarloResult,
    path: Path,
) -> None:
    pos = layout.positions_um
    t = layout.target_mask
    fig, all_axes = plt.subplots(
        1, 5, figsize=(19.5, 4.4), gridspec_kw={"width_ratios": [1, 1, 1, 1, 0.8]}
    )
    axes, hist = all_axes[:4], all_axes[4]
    size = 22 if layout.n_traps < 150 else 12
    lim_lo, lim_hi = pos.min(axis=0) - 4, pos.max(axis=0) + 4
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlim(lim_lo[0], lim_hi[0])
        ax.set_ylim(lim_lo[1], lim_hi[1])
        ax.set_xticks([])
        ax.set_yticks([])
    ax = axes[0]
    ax.scatter(*pos[t].T, s=size, c="tab:blue")
    ax.set_title(f"targets (N = {layout.n_targets})")
    ax = axes[1]
    segs = np.stack([pos[graph.edges[:, 0]], pos[graph.edges[:, 1]]], axis=1)
    ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.6, zorder=1))
    ax.scatter(*pos[t].T, s=size, c="tab:blue", zorder=2, label="target")
    ax.scatter(*pos[~t].T, s=size, c="tab:red", zorder=2, label="reservoir")
    ax.set_title(f"reservoir ({len(layout.reservoir)}) and {len(graph.edges)} allowed edges")
    fig.legend(
        *ax.get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=9, frameon=False
    )
    for ax, o, title in (
        (axes[2], occ, f"random loading ({int(occ.sum())} atoms)"),
        (axes[3], None, f"assembled by {solver}: {plan.n_moves} moves, {plan.status}"),
    ):
        if o is None:
            report = check_plan(layout, occ, plan)
            o = report.final_occupied
            lines = [pos[mv.path] for mv in plan.moves]
            ax.add_collection(
                LineCollection(lines, colors="tab:green", linewidths=0.5, alpha=0.6, zorder=1)
            )
        ax.scatter(*pos.T, s=size, facecolors="none", edgecolors="0.7", linewidths=0.6)
        ax.scatter(*pos[o & t].T, s=size, c="tab:blue", zorder=2)
        ax.scatter(*pos[o & ~t].T, s=size, c="tab:red", zorder=2)
        ax.set_title(title, fontsize=10)
    # defect histograms after one and two cycles (the paper's right-hand column)
    shown = max(5, max(i for c in mc.per_cycle for i, h in enumerate(c.defect_histogram) if h))
    x = np.arange(shown + 1)
    for k, (c, color) in enumerate(zip(mc.per_cycle[:2], ("0.7", "0.25"), strict=False)):
        h = np.asarray(c.defect_histogram[: shown + 1], dtype=float) / mc.shots
        label = f"{c.cycle} cycle{'s' if c.cycle > 1 else ''}: P(0) = {c.p_defect_free:.0%}"
        hist.bar(x - 0.2 + 0.4 * k, h, width=0.4, color=color, label=label)
    hist.set_xticks(x[:: max(1, len(x) // 8)])
    hist.set_xlabel("defects")
    hist.set_ylabel("probability")
    hist.set_title(f"simulated, {mc.shots} shots ({mc.solver})", fontsize=10)
    hist.legend(fontsize=8, frameon=False)
    # 10 um scale bar, as in the paper
    axes[0].plot([lim_lo[0] + 1, lim_lo[0] + 11], [lim_lo[1] + 1.5] * 2, "k-", lw=2)
    fig.suptitle(structure.title)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "docs"))
    parser.add_argument("--repeat", type=int, default=5, help="plan calls per solver (median)")
    parser.add_argument("--shots", type=int, default=300, help="Monte Carlo shots per structure")
    args = parser.parse_args(argv)
    out = Path(args.out)
    (out / "gallery").mkdir(parents=True, exist_ok=True)
    md = [
        "# Gallery of arbitrary structures",
        "",
        "The structures of the paper's Fig. 9, built with `Layout.from_targets` (targets "
        "given, reservoir generated by the Voronoi method, safety and passing distance 4 um) "
        "and planned by every registered solver. Written by "
        f"`nice -n 10 python examples/gallery.py --repeat {args.repeat} --shots {args.shots}` "
        f"(Python {platform.python_version()}, 2-core CPU).",
        "",
        "Each figure: the targets; targets (blue) with the generated reservoir (red) and the "
        "allowed edges of the move graph (grey); one random loading at "
        f"{FILL:.0%} (filled dots are atoms; the first seeded loading with at least N atoms); "
        "the assembled result, with the move paths in green (scale bar 10 um); and, as in "
        "the paper, the distribution of defects after one (light) and two (dark) "
        "rearrangement cycles, simulated with `tweezer_opt.simulate.montecarlo.monte_carlo` "
        f"and the default `LossModel` ({LOSS_TEXT}) at {FILL:.0%} loading. "
        "The table lists, for that loading, the moves, total path length and median "
        "per-shot compute time of each solver, and whether the plan passes both the exact "
        "collision check and the OMPL motion check (`check_plan(..., ompl=True)`).",
        "",
        "How such a layout is made and planned:",
        "",
        "```python",
        "from tweezer_opt import Layout, Planner, check_plan, load",
        "",
        "# targets are traps 0..N-1 in this order; the reservoir follows",
        "layout = Layout.from_targets(",
        "    targets_um, safety_distance_um=4.0, min_passing_distance_um=4.0, reservoir_ratio=1.0",
        ")",
        "# or: dark pixels of a grayscale picture, 5 um apart, at most 110 of them",
        'layout = Layout.from_image("picture.png", spacing_um=5.0, threshold=0.5, max_targets=110)',
        'planner = Planner(layout, "lsap2")  # once per geometry',
        "occupied = load(layout, 0.55, seed=0)  # or the camera image",
        "plan = planner.plan(occupied)  # every shot",
        "report = check_plan(layout, occupied, plan, ompl=True)",
        'assert report.valid and report.extra["ompl_valid"]',
        "```",
        "",
        "The reservoir method (one trap per Voronoi cell where there is room, as close to "
        "its target as the safety distance allows; a compact triangular periphery "
        "otherwise; a repair step for targets cut off by reservoir traps) is described in "
        "`tweezer_opt/geometry/reservoir.py`; targets that no reservoir trap can reach "
        "trigger an `UnreachableTargetWarning` (naming them) when the move graph is built.",
        "",
    ]
    for s in STRUCTURES:
        t0 = time.perf_counter()
        layout = Layout.from_targets(s.targets_um, name=s.slug)
        t_res = time.perf_counter() - t0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnreachableTargetWarning)
            graph = MoveGraph.from_layout(layout)
        occ, seed = first_full_loading(layout)
        rows, plans = run_solvers(layout, occ, args.repeat)
        shown = "auto" if "auto" in plans else "lsap2" if "lsap2" in plans else next(iter(plans))
        mc = monte_carlo(
            layout, shown, shots=args.shots, loss=LOSS, cycles=2, seed=0, progress=False
        )
        draw(s, layout, graph, occ, plans[shown], shown, mc, out / "gallery" / f"{s.slug}.png")
        md += [
            f"## {s.title}",
            "",
            f"N = {layout.n_targets} targets, {len(layout.reservoir)} reservoir traps, "
            f"{len(graph.edges)} allowed edges; reservoir generated in {t_res:.2f} s; "
            f"loading seed {seed}, {int(occ.sum())} atoms. Simulated with {shown}: "
            f"defect-free after one cycle {mc.p_defect_free(1):.0%}, after two "
            f"{mc.p_defect_free(2):.0%} ({mc.shots} shots).",
            "",
            f"![{s.title}](gallery/{s.slug}.png)",
            "",
            "| solver | moves | distance (um) | time per shot (ms) | status "
            "| valid (exact + OMPL) |",
            "|---|---|---|---|---|---|",
            *(
                f"| {r.solver} | {r.moves} | {r.distance} | {r.time_ms} | {r.status} | {r.valid} |"
                for r in rows
            ),
            "",
        ]
        print(f"{s.slug}: N={layout.n_targets}, {len(rows)} solvers", flush=True)
    (out / "gallery.md").write_text("\n".join(md), encoding="utf-8")


if __name__ == "__main__":
    main()
