"""The mts server process (see :mod:`server.main`)."""
