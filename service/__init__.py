"""Runtime of the hanging-garment classification service (no torch, no model_export)."""
