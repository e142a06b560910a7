"""Where the repository's data lives, for every module (one definition of the root)."""
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MODELS = REPO / "models"
SCENARIOS = REPO / "scenarios"
DATABASES = REPO / "databases"
