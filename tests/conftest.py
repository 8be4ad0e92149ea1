"""Shared pytest fixtures. Fixtures imported here are one definition for the whole session
(importing a session fixture into several test modules would build it once per module)."""

from data_fixtures import small_highway_cache  # noqa: F401
