"""The world registry: everything that makes one synthetic world, in one object.

A :class:`World` names its class taxonomy and open-world split, the on-disk
format it is written in, its LiDAR and the range-image geometry the model
projects it to, the scene roles that map to its classes, and how its novel
objects are placed in a street. :data:`WORLDS` holds the registered worlds:
``kitti`` and ``nuscenes`` (one file each in this package). The command line,
the generator, the model's projection and the experiments read it, so a third
world is one new file that calls :func:`register`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from real_mini.data.sensor import SensorConfig
from real_mini.data.taxonomy import SPLITS, Split, Taxonomy
from real_mini.errors import ConfigError


@dataclass(frozen=True)
class World:
    name: str
    taxonomy: Taxonomy
    split: Split  # old / novel classes (Sec. 5.1)
    format: str  # semantickitti | nuscenes: how scans are written and read
    sensor: SensorConfig
    geometry: dict  # range image of the model: height, width, fov_up, fov_down (degrees)
    roles: dict[str, str]  # scene role -> raw class name of the taxonomy
    novel_kinds: tuple[str, ...]  # roles of the novel objects
    novel_rate: float  # how often novel objects appear (its place_novel says how)
    # place_novel(soup, rng, config, half_width, lane_centres, occupied): the novel objects
    place_novel: Callable


WORLDS: dict[str, World] = {}


def register(world: World) -> World:
    """Add a world (its split becomes ``get_split(world.name)``)."""
    if world.name in WORLDS:
        raise ValueError(f"a world named {world.name!r} is already registered")
    WORLDS[world.name] = world
    SPLITS.setdefault(world.name, world.split)
    return world


def get_world(name: str) -> World:
    if name not in WORLDS:
        raise ConfigError(f"unknown world {name!r}; use one of {', '.join(WORLDS)}")
    return WORLDS[name]


def world_for_format(fmt: str | None) -> World:
    """The first registered world written in ``fmt``: its split and range-image geometry are
    those of real data in that format."""
    for w in WORLDS.values():
        if w.format == fmt:
            return w
    known = "|".join(dict.fromkeys(w.format for w in WORLDS.values()))
    raise ConfigError(f"no world is written in format {fmt!r}; use --format {known}")
