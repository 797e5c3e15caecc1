"""Where the novel-view study's training rows and unexplored predictions lie, per variant.

Reads the study's datasets (data/novel_views/datasets/<scenario>-<variant>/manifest.csv)
and unexplored predictions (reports/novel_views/eval-unexplored/seed*/...) and prints, per
scenario and variant, the extent of the training positions along the axis the unexplored
pass leaves the envelope on, and where the predictions of the unexplored pass fall:

- tank1 (unexplored 7 cm above and below the trained depth band): the training z range,
  and the mean z error (predicted - true) of the frames above and below the band's middle;
- simulator (unexplored spiral 20 % further out): the training range of the normalised
  radius sqrt((x / a)^2 + (y / b)^2) (a, b: the spiral's semi-axes, 1 and 2 m), and the
  median normalised radius of the true and predicted unexplored positions.

    python benchmarks/novel_views_extent.py [--root .]
"""

from __future__ import annotations

import argparse
import csv
import glob
from pathlib import Path

import numpy as np

VARIANTS = ("none", "right_camera", "stereo_views", "oracle_views")
SEMI_AXES = (1.0, 2.0)  # conf/scenarios/simulator.yaml trajectory.radii


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _radius(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.hypot(x / SEMI_AXES[0], y / SEMI_AXES[1])


def _columns(rows: list[dict[str, str]], *names: str) -> list[np.ndarray]:
    return [np.array([float(r[n]) for r in rows]) for n in names]


def report(root: Path, scenario: str, variant: str) -> str:
    manifest = _rows(root / f"data/novel_views/datasets/{scenario}-{variant}/manifest.csv")
    x, y, z = _columns([r for r in manifest if r["split"] == "train"], "px", "py", "pz")
    if scenario == "simulator":
        r = _radius(x, y)
        line = f"{scenario:9s} {variant:12s} train radius {r.min():.3f}..{r.max():.3f}"
    else:
        line = f"{scenario:9s} {variant:12s} train z {z.min():.3f}..{z.max():.3f} m"
    pattern = f"reports/novel_views/eval-unexplored/seed*/posenet_googlenet-{scenario}_{variant}"
    for folder in sorted(glob.glob(str(root / pattern))):
        rows = _rows(Path(folder) / "predictions.csv")
        tx, ty, tz, px, py, pz = _columns(
            rows, "true_px", "true_py", "true_pz", "pred_px", "pred_py", "pred_pz"
        )
        seed = Path(folder).parent.name
        if scenario == "simulator":
            true, pred = np.median(_radius(tx, ty)), np.median(_radius(px, py))
            line += f" | {seed}: radius true {true:.2f} predicted {pred:.2f}"
        else:
            hi = tz > np.median(tz)
            above, below = np.mean(pz[hi] - tz[hi]), np.mean(pz[~hi] - tz[~hi])
            line += f" | {seed}: z error above {100 * above:+.1f} cm, below {100 * below:+.1f} cm"
    return line


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("."))
    args = parser.parse_args()
    for scenario in ("tank1", "simulator"):
        for variant in VARIANTS:
            print(report(args.root, scenario, variant))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
