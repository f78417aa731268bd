"""Class taxonomies of SemanticKITTI and nuScenes-lidarseg, and open-world splits.

This module is the single place where class lists live. Everything else asks a
:class:`Taxonomy` (raw ids -> training ids, names, palette) or a :class:`Split`
(which training classes are old, which are novel and in which order, which are
used for unknown-object synthesis, K_syn in Sec. 4.2 of the paper).

Label spaces
------------
* **raw ids**: what is stored on disk (``semantic-kitti.yaml`` ids, or the 32
  nuScenes-lidarseg general classes).
* **training ids**: the benchmark classes (19 for SemanticKITTI, 16 for the
  nuScenes challenge), ``0`` = ignore, exactly as the official learning maps.
* **model ids**: the order the REAL network uses (paper Sec. 3, Eq. 2-3):
  ``0`` = unknown, ``1..C`` = old classes, ``C+1..C+n`` = novel classes in
  their incremental order, and :data:`IGNORE` for void points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from real_mini.errors import ConfigError

#: model-space id of void points (``ignore_index`` of every loss).
IGNORE = -1
#: model-space id of the unknown class (class 0 of the paper).
UNKNOWN = 0
#: highlight colour of unknown points in every figure (the paper's pink).
UNKNOWN_RGB = (255, 20, 147)


@dataclass(frozen=True)
class Taxonomy:
    """A data set's raw ids, its learning map and its training classes."""

    name: str
    raw_names: dict[int, str]
    learning_map: dict[int, int]
    class_names: tuple[str, ...]  # training id i+1 -> class_names[i]
    palette: tuple[tuple[int, int, int], ...]  # RGB per training id, index 0 = ignore

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    def train_id(self, name: str) -> int:
        """Training id of a class name (1-based); raises ConfigError if unknown."""
        try:
            return self.class_names.index(name) + 1
        except ValueError:
            raise ConfigError(
                f"class {name!r} does not exist in {self.name}; choose one of "
                f"{', '.join(self.class_names)}"
            ) from None

    def raw_id(self, name: str) -> int:
        """Raw on-disk id of a raw class name."""
        for k, v in self.raw_names.items():
            if v == name:
                return k
        raise ConfigError(f"raw class {name!r} does not exist in {self.name}")

    def lut(self) -> np.ndarray:
        """Look-up table raw id -> training id (unmapped raw ids give -1)."""
        lut = np.full(max(self.learning_map) + 1, -1, dtype=np.int64)
        for raw, tid in self.learning_map.items():
            lut[raw] = tid
        return lut

    def palette_array(self) -> np.ndarray:
        """(num_classes+1, 3) uint8 colours indexed by training id."""
        return np.asarray(self.palette, dtype=np.uint8)


def _bgr(c: tuple[int, int, int]) -> tuple[int, int, int]:
    return (c[2], c[1], c[0])


# semantic-kitti.yaml (Behley et al., ICCV 2019): labels, learning_map, color_map (BGR there).
_SK_RAW = {
    0: "unlabeled", 1: "outlier", 10: "car", 11: "bicycle", 13: "bus", 15: "motorcycle",
    16: "on-rails", 18: "truck", 20: "other-vehicle", 30: "person", 31: "bicyclist",
    32: "motorcyclist", 40: "road", 44: "parking", 48: "sidewalk", 49: "other-ground",
    50: "building", 51: "fence", 52: "other-structure", 60: "lane-marking",
    70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign",
    99: "other-object", 252: "moving-car", 253: "moving-bicyclist", 254: "moving-person",
    255: "moving-motorcyclist", 256: "moving-on-rails", 257: "moving-bus",
    258: "moving-truck", 259: "moving-other-vehicle",
}
_SK_MAP = {
    0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6, 31: 7, 32: 8,
    40: 9, 44: 10, 48: 11, 49: 12, 50: 13, 51: 14, 52: 0, 60: 9, 70: 15, 71: 16,
    72: 17, 80: 18, 81: 19, 99: 0, 252: 1, 253: 7, 254: 6, 255: 8, 256: 5, 257: 5,
    258: 4, 259: 5,
}
_SK_CLASSES = (
    "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist",
    "motorcyclist", "road", "parking", "sidewalk", "other-ground", "building", "fence",
    "vegetation", "trunk", "terrain", "pole", "traffic-sign",
)
# colour of each training class = color_map of its canonical raw id
_SK_CANON = (10, 11, 15, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 70, 71, 72, 80, 81)
_SK_BGR = {
    10: (245, 150, 100), 11: (245, 230, 100), 15: (150, 60, 30), 18: (180, 30, 80),
    20: (255, 0, 0), 30: (30, 30, 255), 31: (200, 40, 255), 32: (90, 30, 150),
    40: (255, 0, 255), 44: (255, 150, 255), 48: (75, 0, 75), 49: (75, 0, 175),
    50: (0, 200, 255), 51: (50, 120, 255), 70: (0, 175, 0), 71: (0, 60, 135),
    72: (80, 240, 150), 80: (150, 240, 255), 81: (0, 0, 255),
}

SEMANTIC_KITTI = Taxonomy(
    name="semantickitti",
    raw_names=_SK_RAW,
    learning_map=_SK_MAP,
    class_names=_SK_CLASSES,
    palette=((0, 0, 0),) + tuple(_bgr(_SK_BGR[r]) for r in _SK_CANON),
)

# nuScenes-lidarseg: 32 general classes (category.json order) -> 16 challenge classes
# (the mapping of the nuScenes devkit's lidarseg challenge).
_NS_RAW = {
    0: "noise", 1: "animal", 2: "human.pedestrian.adult", 3: "human.pedestrian.child",
    4: "human.pedestrian.construction_worker", 5: "human.pedestrian.personal_mobility",
    6: "human.pedestrian.police_officer", 7: "human.pedestrian.stroller",
    8: "human.pedestrian.wheelchair", 9: "movable_object.barrier",
    10: "movable_object.debris", 11: "movable_object.pushable_pullable",
    12: "movable_object.trafficcone", 13: "static_object.bicycle_rack",
    14: "vehicle.bicycle", 15: "vehicle.bus.bendy", 16: "vehicle.bus.rigid",
    17: "vehicle.car", 18: "vehicle.construction", 19: "vehicle.emergency.ambulance",
    20: "vehicle.emergency.police", 21: "vehicle.motorcycle", 22: "vehicle.trailer",
    23: "vehicle.truck", 24: "flat.driveable_surface", 25: "flat.other",
    26: "flat.sidewalk", 27: "flat.terrain", 28: "static.manmade", 29: "static.other",
    30: "static.vegetation", 31: "vehicle.ego",
}
_NS_CLASSES = (
    "barrier", "bicycle", "bus", "car", "construction_vehicle", "motorcycle",
    "pedestrian", "traffic_cone", "trailer", "truck", "driveable_surface", "other_flat",
    "sidewalk", "terrain", "manmade", "vegetation",
)
_NS_MAP = {
    0: 0, 1: 0, 2: 7, 3: 7, 4: 7, 5: 0, 6: 7, 7: 0, 8: 0, 9: 1, 10: 0, 11: 0, 12: 8,
    13: 0, 14: 2, 15: 3, 16: 3, 17: 4, 18: 5, 19: 0, 20: 0, 21: 6, 22: 9, 23: 10,
    24: 11, 25: 12, 26: 13, 27: 14, 28: 15, 29: 0, 30: 16, 31: 0,
}
NUSCENES = Taxonomy(
    name="nuscenes",
    raw_names=_NS_RAW,
    learning_map=_NS_MAP,
    class_names=_NS_CLASSES,
    palette=(
        (0, 0, 0), (112, 128, 144), (220, 20, 60), (255, 127, 80), (255, 158, 0),
        (233, 150, 70), (255, 61, 99), (0, 0, 230), (47, 79, 79), (255, 140, 0),
        (255, 99, 71), (0, 207, 191), (175, 0, 75), (75, 0, 75), (112, 180, 60),
        (222, 184, 135), (0, 175, 0),
    ),
)

TAXONOMIES = {t.name: t for t in (SEMANTIC_KITTI, NUSCENES)}


def get_taxonomy(name: str) -> Taxonomy:
    try:
        return TAXONOMIES[name]
    except KeyError:
        raise ConfigError(
            f"unknown data format {name!r}; use one of {', '.join(TAXONOMIES)}"
        ) from None


@dataclass(frozen=True)
class Split:
    """An open-world split (paper Sec. 5.1): old classes K_0, novel classes U, K_syn.

    ``novel`` is ordered: incremental step k introduces ``novel[k-1]``.
    """

    taxonomy: Taxonomy
    novel: tuple[str, ...]
    k_syn: tuple[str, ...]
    old: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        names = set(self.taxonomy.class_names)
        for group, values in (("novel", self.novel), ("k_syn", self.k_syn), ("old", self.old)):
            for v in values:
                if v not in names:
                    raise ConfigError(
                        f"split field {group!r} names class {v!r}, which {self.taxonomy.name} "
                        f"does not have; choose from {', '.join(self.taxonomy.class_names)}"
                    )
        if not self.old:
            old = tuple(c for c in self.taxonomy.class_names if c not in self.novel)
            object.__setattr__(self, "old", old)
        overlap = set(self.old) & set(self.novel)
        if overlap:
            raise ConfigError(f"classes {sorted(overlap)} are both old and novel")
        bad_syn = set(self.k_syn) - set(self.old)
        if bad_syn:
            raise ConfigError(f"K_syn classes {sorted(bad_syn)} must be old classes")

    @property
    def num_old(self) -> int:
        return len(self.old)

    @property
    def model_classes(self) -> tuple[str, ...]:
        """Names in model-id order: index 0 is 'unknown'."""
        return ("unknown",) + self.old + self.novel

    def to_model_lut(self, known_novel: int = 0, novel_as: str = "ignore") -> np.ndarray:
        """Look-up table training id -> model id.

        ``known_novel`` novel classes (in order) keep their own model ids
        (C+1..C+known_novel). The other novel classes become ``IGNORE``
        (``novel_as='ignore'``, training: novel labels are void) or ``UNKNOWN``
        (``novel_as='unknown'``, evaluation of the open set).
        """
        if novel_as not in ("ignore", "unknown"):
            raise ConfigError(f"novel_as must be 'ignore' or 'unknown', got {novel_as!r}")
        lut = np.full(self.taxonomy.num_classes + 1, IGNORE, dtype=np.int64)
        for i, name in enumerate(self.old):
            lut[self.taxonomy.train_id(name)] = 1 + i
        for k, name in enumerate(self.novel):
            tid = self.taxonomy.train_id(name)
            if k < known_novel:
                lut[tid] = 1 + self.num_old + k
            else:
                lut[tid] = IGNORE if novel_as == "ignore" else UNKNOWN
        return lut

    def model_ids(self, names: tuple[str, ...]) -> list[int]:
        return [self.model_classes.index(n) for n in names]

    def model_palette(self) -> np.ndarray:
        """(1 + C + n, 3) uint8 colours in model-id order; unknown is pink."""
        pal = self.taxonomy.palette_array()
        ids = [self.taxonomy.train_id(n) for n in self.old + self.novel]
        rows = [UNKNOWN_RGB] + [tuple(pal[i]) for i in ids]
        return np.asarray(rows, dtype=np.uint8)

    def to_dict(self) -> dict:
        return {"taxonomy": self.taxonomy.name, "novel": list(self.novel),
                "k_syn": list(self.k_syn), "old": list(self.old)}

    @classmethod
    def from_dict(cls, d: dict) -> Split:
        return cls(get_taxonomy(d["taxonomy"]), tuple(d["novel"]), tuple(d["k_syn"]),
                   tuple(d.get("old", ())))


#: paper Sec. 5.1: SemanticKITTI 18 old + 1 novel, K_syn = {car}.
KITTI_SPLIT = Split(SEMANTIC_KITTI, novel=("other-vehicle",), k_syn=("car",))
#: paper Sec. 5.1: nuScenes 12 old + 4 novel, K_syn = {car, bus, truck}.
NUSCENES_SPLIT = Split(
    NUSCENES,
    novel=("barrier", "construction_vehicle", "traffic_cone", "trailer"),
    k_syn=("car", "bus", "truck"),
)
SPLITS = {"kitti": KITTI_SPLIT, "nuscenes": NUSCENES_SPLIT}


def get_split(world: str) -> Split:
    try:
        return SPLITS[world]
    except KeyError:
        raise ConfigError(f"unknown world {world!r}; use one of {', '.join(SPLITS)}") from None
