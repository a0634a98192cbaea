"""drake_twin.planning (see docs/architecture.md)."""
