"""``tweezer-opt compile`` and the assembly-time columns of ``tweezer-opt plan``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from tweezer_opt.cli import main
from tweezer_opt.hardware.aod import AodProgram

# a small layout and SLM so that the hologram takes a fraction of a second
CONFIG = """
[layout]
lattice = "square"
rows = 6
cols = 6
target = { shape = "compact", rows = 4, cols = 4 }

[loading]
seed = 3
shots = 1

[calibration.slm]
shape_px = [128, 128]
focal_length_mm = 1.5
"""


@pytest.fixture
def config_file(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(CONFIG, encoding="utf-8")
    return path


def test_plan_prints_assembly_time(config_file, tmp_path, capsys):
    assert main(["plan", str(config_file), "--out", str(tmp_path / "plan.json")]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.lstrip().startswith("shot"))
    assert "assembly_ms" in header and "no_travel_ms" in header
    row = out.splitlines()[out.splitlines().index(header) + 1].split()
    moves, with_travel, without = int(row[3]), float(row[7]), float(row[8])
    assert with_travel >= without >= 0.6 * moves


def test_compile_writes_every_output(config_file, tmp_path, capsys):
    plan_path = tmp_path / "plan.json"
    assert main(["plan", str(config_file), "--out", str(plan_path)]) == 0
    out_dir = tmp_path / "compiled"
    code = main(
        [
            "compile",
            str(config_file),
            "--plan",
            str(plan_path),
            "--out",
            str(out_dir),
            "--iterations",
            "20",
            "--waveform-ms",
            "0.01",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "assembly" in printed and "uniformity" in printed
    for name in (
        "hologram.png",
        "hologram.npz",
        "aod_program.npz",
        "trajectory.png",
        "trajectory_start.png",
        "hologram_focal_plane.png",
        "summary.json",
    ):
        assert (out_dir / name).is_file(), name
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["aod_duration_s"] == pytest.approx(summary["assembly_with_travel_s"])
    assert np.asarray(Image.open(out_dir / "hologram.png")).shape == (128, 128)
    program = AodProgram.load_npz(out_dir / "aod_program.npz")
    assert program.info["n_moves"] == summary["n_moves"]
    with np.load(out_dir / "aod_program.npz") as data:
        assert data["waveform"].shape == (2, 6250)


def test_compile_errors(config_file, tmp_path, capsys):
    assert main(["compile", str(config_file), "--plan", str(tmp_path / "missing.json")]) == 2
    assert "cannot read plan file" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "moves": [{"path": [0, 99]}],
                "status": "complete",
                "solver": "x",
                "n_targets": 16,
                "n_atoms": 1,
                "n_empty_targets": 1,
                "n_filled_targets": 1,
                "total_distance_um": 1.0,
            }
        )
    )
    assert main(["compile", str(config_file), "--plan", str(bad), "--out", str(tmp_path)]) == 2
    assert "move 0 refers to trap 99, out of range for 36 traps" in capsys.readouterr().err
    other = tmp_path / "other.json"
    other.write_text(bad.read_text().replace('"n_targets": 16', '"n_targets": 196'))
    assert main(["compile", str(config_file), "--plan", str(other), "--out", str(tmp_path)]) == 2
    assert "was made for 196 targets but the layout" in capsys.readouterr().err


def test_compile_a_parallel_plan_writes_one_program_per_batch(config_file, tmp_path, capsys):
    plan_path = tmp_path / "plan.json"
    args = ["plan", str(config_file), "--solver", "parallel_compression", "--out", str(plan_path)]
    assert main(args) == 0
    n_batches = len(json.loads(plan_path.read_text())["batches"])
    out_dir = tmp_path / "compiled"
    args = ["compile", str(config_file), "--plan", str(plan_path), "--out", str(out_dir)]
    assert main([*args, "--iterations", "5", "--waveform-ms", "0.01"]) == 0
    summary = json.loads((out_dir / "summary.json").read_text())
    files = sorted((out_dir / "aod_batches").glob("batch_*.npz"))
    assert len(files) == summary["aod_programs"] == n_batches > 0
    programs = [AodProgram.load_npz(f) for f in files]
    assert [p.info["batch"] for p in programs] == list(range(n_batches))
    assert sum(p.duration_s for p in programs) == pytest.approx(summary["aod_duration_s"])
    assert summary["aod_duration_s"] == pytest.approx(summary["assembly_with_travel_s"])
    with np.load(files[0]) as data:
        assert data["waveform"].shape == (2, 6250)
    assert not (out_dir / "aod_program.npz").exists()


def test_compile_checks_the_calibrated_tone_spacing(config_file, tmp_path, capsys):
    plan_path = tmp_path / "plan.json"
    args = ["plan", str(config_file), "--solver", "parallel_compression", "--out", str(plan_path)]
    assert main(args) == 0
    wide = tmp_path / "wide.toml"
    # tones of neighbouring rows/columns are 5 um apart: a 6 um minimum must be refused
    wide.write_text(CONFIG + "\n[calibration.aod]\nmin_tone_spacing_um = 6.0\n", encoding="utf-8")
    args = ["compile", str(wide), "--plan", str(plan_path), "--out", str(tmp_path / "c")]
    capsys.readouterr()
    assert main([*args, "--iterations", "5"]) == 2
    err = capsys.readouterr().err
    assert "min_tone_spacing_um" in err and "at least 6 um apart" in err


def test_compile_a_parallel_plan_with_nothing_to_move(tmp_path) -> None:
    from tweezer_opt import Layout, Planner
    from tweezer_opt.hardware.export import compile_to_dir

    layout = Layout.from_lattice("square", 6, 6, target={"shape": "compact", "rows": 4, "cols": 4})
    plan = Planner(layout, "parallel_compression").plan(np.ones(layout.n_traps, dtype=bool))
    assert plan.batches == [] and plan.moves == []
    summary = compile_to_dir(layout, plan, tmp_path / "out", iterations=2)
    assert summary["n_moves"] == 0 and summary["aod_programs"] == 1
    assert (tmp_path / "out" / "aod_program.npz").is_file()


def test_plan_uses_the_calibrated_tone_spacing(tmp_path, capsys):
    wide = tmp_path / "wide.toml"
    wide.write_text(CONFIG + "\n[calibration.aod]\nmin_tone_spacing_um = 6.0\n", encoding="utf-8")
    plan_path = tmp_path / "plan.json"
    args = ["plan", str(wide), "--solver", "parallel_compression", "--out", str(plan_path)]
    assert main(args) == 0
    assert "'min_tone_spacing_um': 6.0" in capsys.readouterr().out
    # planned with the calibrated spacing, so it compiles under that calibration
    args = ["compile", str(wide), "--plan", str(plan_path), "--out", str(tmp_path / "c")]
    assert main([*args, "--iterations", "2"]) == 0
