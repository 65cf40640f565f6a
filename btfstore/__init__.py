"""btfstore."""
