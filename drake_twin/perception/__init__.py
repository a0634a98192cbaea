"""drake_twin.perception (see docs/architecture.md)."""
