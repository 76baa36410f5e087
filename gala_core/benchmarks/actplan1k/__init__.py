"""ActPlan-1K: reading the release (``dataset``)."""
