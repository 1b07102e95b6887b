"""The whole framework with default budgets through a local service (`mpctune demo`).

Last line: ``demo wall_s=<…> labels=<…> regions_improved=<k>/12 mean_score_gain=<…>``.
Pass ``--quick`` for the CI budgets.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    argv = [sys.executable, "-m", "mpctune.cli", "demo", "--report", str(OUT / "demo.html")]
    proc = subprocess.run([*argv, *sys.argv[1:]], capture_output=True, text=True, check=False)
    sys.stderr.write(proc.stderr[-2000:])
    lines = proc.stdout.strip().splitlines()
    print("\n".join(lines[-25:-1]))
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"mpctune demo failed ({proc.returncode})")
    print(lines[-1])


if __name__ == "__main__":
    main()
