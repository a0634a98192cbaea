"""drake_twin.viz (see docs/architecture.md)."""
