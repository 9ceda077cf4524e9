"""Fixtures for the recording tests: real ``mts sim`` runs in subprocesses (shared by the session)."""

import pytest
from rec_helpers import sim_run


@pytest.fixture(scope="session")
def greedy_run(tmp_path_factory):
    """A small greedy run that detects (5x5, 3 searchers, at most 60 steps)."""
    return sim_run(tmp_path_factory, "greedy", "grid=[5,5]", "searcher_policy=greedy", "max_steps=60")


@pytest.fixture(scope="session")
def lookahead_run(tmp_path_factory):
    """A few steps of the paper's lookahead searchers, whose decision values get recorded.

    (alpha = 0.05 so it does not detect within them; beta and epsilon stay at their defaults so the
    run shares the greedy run's Phase 1 table.)
    """
    return sim_run(tmp_path_factory, "lookahead", "grid=[5,5]", "max_steps=6", "alpha=0.05")
