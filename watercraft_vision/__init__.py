"""watercraft_vision."""
