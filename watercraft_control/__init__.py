"""watercraft_control."""
