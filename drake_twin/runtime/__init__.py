"""Executors, caching, run folders and logging. Holds no global state."""

from drake_twin.runtime.executors import ExecutorConfig, RolloutExecutor, candidate_rng, make_executor
from drake_twin.runtime.files import (
    atomic_directory,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    atomic_write_yaml,
)

from drake_twin.runtime.run_folder import RunFolder, hash_folder, stage_key

__all__ = ["ExecutorConfig", "RolloutExecutor", "candidate_rng", "make_executor",
           "RunFolder", "hash_folder", "stage_key", "atomic_directory", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "atomic_write_yaml"]
