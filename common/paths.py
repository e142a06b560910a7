"""Where the repository's data lives, for every module (one definition of the root)."""
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MODELS = REPO / "models"
SCENARIOS = REPO / "scenarios"
DATABASES = REPO / "databases"


def check_checkout(script: str) -> None:
    """Exits with one line (code 2) when `script` (a benchmark's `__file__`) lies in another
    checkout than the code it imports. `python benchmarks/X.py` run from a git worktree
    imports the checkout the editable install names, not the worktree's, unless PYTHONPATH
    names the worktree; it would measure the other checkout's code without a word."""
    for parent in Path(script).resolve().parents:
        if (parent / "common" / "paths.py").is_file():
            if parent != REPO:
                print(f"error: {script} is in {parent}, but the code it imports is {REPO}'s "
                      f"(run it with PYTHONPATH={parent})", file=sys.stderr)
                raise SystemExit(2)
            return
