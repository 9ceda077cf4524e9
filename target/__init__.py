"""The mts target process (see :mod:`target.main`)."""
