"""Running the `uwpose` command from a benchmark (a helper module, not a benchmark).

The scripts that time or study whole verbs (training, evaluating, synthesising) run each
in its own process, as `dvc repro` does, so that their figures include what a user's run
pays: the imports, the start-up, the exit.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_uwpose(*args: str, tail: int = 8) -> float:
    """Run `uwpose ARGS...` in the repository root; its wall seconds. A failure stops the
    benchmark with the command and the last ``tail`` lines it wrote."""
    command = [sys.executable, "-m", "uwpose.cli", *args]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        lines = (done.stderr or done.stdout).strip().splitlines()[-tail:]
        raise SystemExit(f"{' '.join(command)} failed:\n" + "\n".join(lines))
    return time.perf_counter() - start
