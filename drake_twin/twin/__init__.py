"""drake_twin.twin (see docs/architecture.md)."""
