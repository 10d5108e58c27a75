"""Ground world: roads and nodes."""
