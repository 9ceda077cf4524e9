"""The policy protocol (docs/policies.md): what a plug-in searcher or target policy receives and returns."""

from common.model.protocol import SearcherPolicy, SearcherView, TargetPolicy, TargetView

__all__ = ["SearcherPolicy", "SearcherView", "TargetPolicy", "TargetView"]
