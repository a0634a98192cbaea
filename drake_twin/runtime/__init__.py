"""Executors, caching, run folders and logging. Holds no global state."""

from drake_twin.runtime.files import (
    atomic_directory,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    atomic_write_yaml,
)

__all__ = ["atomic_directory", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "atomic_write_yaml"]
