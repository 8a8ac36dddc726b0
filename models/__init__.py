"""The MJCF files: the one source of robot dimensions and map geometry."""
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent


def model_path(name: str) -> Path:
    """Path of a model file in this folder, e.g. ``model_path("m3pi.xml")``."""
    return MODELS_DIR / name
