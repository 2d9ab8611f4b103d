"""The one exception of the bag layer."""


class BagError(Exception):
    """A bag that cannot be read or written, with a one-line message fit for the user."""
