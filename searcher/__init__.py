"""An mts searcher process (see :mod:`searcher.main`)."""
