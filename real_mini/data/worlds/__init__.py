"""The registered synthetic worlds (see :mod:`real_mini.data.worlds.base`)."""

from real_mini.data.worlds import kitti, nuscenes  # noqa: F401  (they register themselves)
from real_mini.data.worlds.base import WORLDS, World, get_world, register, world_for_format

__all__ = ["WORLDS", "World", "get_world", "register", "world_for_format"]
