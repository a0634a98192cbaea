"""drake_twin.vlm (see docs/architecture.md)."""
