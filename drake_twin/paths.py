"""Where the package finds its model files and the optional real-data fixtures."""

from __future__ import annotations

import os
import pathlib

__all__ = ["REPO_ROOT", "models_dir", "sdf_templates_dir", "data_dir", "cache_dir"]

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]


def models_dir() -> pathlib.Path:
    """``models/`` (robot models, object library, materials); ``DRAKE_TWIN_MODELS`` overrides."""
    return pathlib.Path(os.environ.get("DRAKE_TWIN_MODELS", REPO_ROOT / "models"))


def sdf_templates_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("DRAKE_TWIN_SDF_TEMPLATES", REPO_ROOT / "sdf_templates"))


def data_dir() -> pathlib.Path:
    """Real-data fixtures (``../shared/data`` beside the repo); ``DRAKE_TWIN_DATA`` overrides.
    May not exist: callers check and skip or fail with a clear message."""
    return pathlib.Path(os.environ.get("DRAKE_TWIN_DATA", REPO_ROOT.parent / "shared" / "data"))


def cache_dir() -> pathlib.Path:
    """Generated meshes and other derived files; ``DRAKE_TWIN_CACHE`` overrides.
    Default ``.cache/`` in the repo (git-ignored)."""
    path = pathlib.Path(os.environ.get("DRAKE_TWIN_CACHE", REPO_ROOT / ".cache"))
    return path
