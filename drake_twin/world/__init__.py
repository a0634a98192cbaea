"""drake_twin.world (see docs/architecture.md)."""
