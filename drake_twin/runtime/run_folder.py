"""The run folder: one per ``plan()`` call, every file written atomically.

Layout::

    RUN/
      config.yaml      the full planning config (defaults filled in)
      inputs.json      SHA-256 of every file of the Episode, the seed, the phase
      taskspec.json    what the instruction asks
      perception.json + perception.npz   grounded objects (masks), table, grasps
      twins/           SDF + meshes + <name>.twin.json per twin, twins.json
      candidates.json  candidate poses, IK, outcome poses, labels, GP probabilities
      plan.json        the Plan
      log.txt          the log of the run (appended on each rerun)

Resuming: a stage stores the key of what it was computed from (input hashes,
config, seed; :func:`stage_key`) in its file; :meth:`RunFolder.cached` returns the
stored result when the key matches, so a rerun with the same inputs skips finished
stages (twins, rollouts) and yields the same plan.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import pathlib
from typing import Any, Iterator

from drake_twin.runtime.files import atomic_write_json, atomic_write_yaml

__all__ = ["RunFolder", "hash_folder", "stage_key"]


def hash_folder(folder: str | pathlib.Path) -> dict[str, str]:
    """``{relative path: sha256 hex}`` of every file under ``folder`` (sorted)."""
    folder = pathlib.Path(folder)
    out = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        out[path.relative_to(folder).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def stage_key(*parts: Any) -> str:
    """SHA-256 of the JSON of ``parts`` (sorted keys): what a stage was computed from."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


class RunFolder:
    """A run folder at ``path`` (created)."""

    def __init__(self, path: str | pathlib.Path):
        self.path = pathlib.Path(path)
        self.path.mkdir(parents=True, exist_ok=True)

    def __truediv__(self, name: str) -> pathlib.Path:
        return self.path / name

    def write_json(self, name: str, data: Any) -> pathlib.Path:
        return atomic_write_json(self.path / name, data)

    def write_yaml(self, name: str, data: Any) -> pathlib.Path:
        return atomic_write_yaml(self.path / name, data)

    def read_json(self, name: str) -> Any | None:
        path = self.path / name
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError:
            return None  # a file from an older, broken run: recompute

    def cached(self, name: str, key: str) -> Any | None:
        """The ``data`` stored in ``name`` by :meth:`store` under ``key``, else None."""
        stored = self.read_json(name)
        if isinstance(stored, dict) and stored.get("key") == key:
            return stored.get("data")
        return None

    def store(self, name: str, key: str, data: Any) -> pathlib.Path:
        return self.write_json(name, {"key": key, "data": data})

    @contextlib.contextmanager
    def logging_to(self, logger_name: str = "drake_twin", level: int = logging.INFO) -> Iterator[pathlib.Path]:
        """Append the named logger's records to ``log.txt`` while the block runs."""
        handler = logging.FileHandler(self.path / "log.txt", encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        handler.setLevel(level)
        logger = logging.getLogger(logger_name)
        old_level = logger.level
        if logger.getEffectiveLevel() > level:
            logger.setLevel(level)
        logger.addHandler(handler)
        try:
            yield self.path / "log.txt"
        finally:
            logger.removeHandler(handler)
            logger.setLevel(old_level)
            handler.close()
