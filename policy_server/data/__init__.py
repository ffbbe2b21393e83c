"""Demonstration data: the episode format, bag import, chunk cutting."""
from policy_server.data.episodes import (
    Episode,
    EpisodeFormatError,
    load_episode,
    load_episodes,
    save_episode,
)

__all__ = ["Episode", "EpisodeFormatError", "load_episode", "load_episodes", "save_episode"]
