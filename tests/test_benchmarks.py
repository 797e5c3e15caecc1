"""Each benchmark runs end to end at its smallest size and prints its table.

Not timings (the figures are not checked): the benchmarks import the package's internals
and rot when those change (bench_generate crashed for weeks after load_scenario began
returning its typed view as well). Each runs as a user runs it, as a script.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RUNS = {
    "bench_fuse.py": (["--seconds", "2", "--rounds", "1", "-n", "20"], "OnlineFusion"),
    "bench_generate.py": (["--size", "64x48", "--frames", "12"], "all scenarios at full size"),
    # One small preset: every preset goes through the same export code (PoseNetwork).
    "bench_latency.py": (
        ["--presets", "posenet_googlenet", "--resolution", "32", "-n", "1", "--rounds", "1"],
        "p50/ref fp32",
    ),
    "bench_ingest.py": (["--frames", "12", "--size", "64x48", "--repeats", "1"], "frames/s"),
    "bench_parallel.py": (
        ["--crop", "32", "--batch", "4", "--processes", "2", "--steps", "1", "--warmup", "0"]
        + ["--rounds", "1"],
        "images/s summed over processes",
    ),
    "bench_progressive.py": (
        ["--crop", "32", "--scale", "0.5", "--epochs", "2", "--max-epochs", "3", "--batch", "2"]
        + ["--steps", "1", "--rounds", "1"],
        "training step time",
    ),
    "profile_cpu224.py": (
        ["--work", "cpu224", "--frames", "90", "--size", "64x48", "--image-size", "40"]
        + ["--crop", "32", "--epochs", "1"],
        "retrieval / model",
    ),
    "quality_synthesize.py": (
        ["--work", "quality", "--frames", "40", "--waters", "clear", "--every", "10"],
        "psnr_valid",
    ),
    "bench_step_variants.py": (
        ["--crop", "32", "--batch", "2", "--steps", "1", "--rounds", "1", "--threads", "1"],
        "x autocast",
    ),
    "bench_synthesize.py": (["--pairs", "2", "--size", "64x48", "--repeat", "1"], "views/s"),
    "bench_train.py": (
        [
            "--presets",
            "posenet_googlenet",
            "--crop",
            "32",
            "--batch",
            "2",
            "--steps",
            "1",
            "--warmup",
            "0",
            "--repeats",
            "1",
            "--threads",
            "1",
        ],
        "(images/s)",
    ),  # fmt: skip
}


@pytest.mark.parametrize("script", sorted(RUNS))
def test_the_benchmark_runs_at_its_smallest_size(script: str, tmp_path: Path) -> None:
    args, expected = RUNS[script]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert expected in done.stdout, done.stdout[-3000:]
    # Figures mean nothing without the processor: its model and whether AMX was there.
    header = next((ln for ln in done.stdout.splitlines() if ln.startswith("CPU: ")), "")
    assert "cores;" in header and "AMX" in header, done.stdout[:1000]


def test_every_benchmark_script_is_run_here_or_said_why_not() -> None:
    # data-bound or minutes-long: run by hand (docs/performance.md gives the commands)
    by_hand = {"ablate_recipe.py", "novel_views_extent.py", "uncertainty_distance.py"}
    # _-prefixed modules are the scripts' shared helpers, not benchmarks
    scripts = {p.name for p in (ROOT / "benchmarks").glob("*.py") if not p.name.startswith("_")}
    assert scripts == set(RUNS) | by_hand
