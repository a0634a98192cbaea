"""drake_twin.sim (see docs/architecture.md)."""
