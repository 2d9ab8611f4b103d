"""watercraft_msgs_py."""
