"""SemanticKITTI's label ids in one place: raw ids and names, the moving ids, the learning maps, LiDAR-MOS's 9/251.

Everything here is read off semantic-kitti-api's ``config/semantic-kitti.yaml`` (raw ids, names,
``learning_map`` / ``learning_map_inv`` of the 20 training classes) and
``config/semantic-kitti-mos.yaml`` (static / moving), and LiDAR-MOS's prediction files (9 static,
251 moving). A raw id is the lower 16 bits of a ``.label`` value; the upper 16 are the instance.
"""

from __future__ import annotations

LABEL_NAMES: dict[int, str] = {
    0: "unlabeled", 1: "outlier", 10: "car", 11: "bicycle", 13: "bus", 15: "motorcycle", 16: "on-rails",
    18: "truck", 20: "other-vehicle", 30: "person", 31: "bicyclist", 32: "motorcyclist", 40: "road",
    44: "parking", 48: "sidewalk", 49: "other-ground", 50: "building", 51: "fence", 52: "other-structure",
    60: "lane-marking", 70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign",
    99: "other-object", 252: "moving-car", 253: "moving-bicyclist", 254: "moving-person",
    255: "moving-motorcyclist", 256: "moving-on-rails", 257: "moving-bus", 258: "moving-truck",
    259: "moving-other-vehicle",
}
ID = {label: raw for raw, label in LABEL_NAMES.items()}  # name -> raw id: ID["car"] == 10
N_IDS = 260  # raw ids are < 260 in SemanticKITTI

UNLABELED_IDS = (0, 1)  # unlabeled, outlier: never scored
# The moving ids: moving-car 252 ... moving-other-vehicle 259, and 251 (LiDAR-MOS's "moving" without a class).
MOVING_IDS = tuple(range(251, 260))
# Each moving id's static class.
MOVING_TO_STATIC = {252: 10, 253: 31, 254: 30, 255: 32, 256: 16, 257: 13, 258: 18, 259: 20}
# semantic-kitti-mos.yaml's static ids (9: LiDAR-MOS's "static" without a class).
MOS_STATIC_IDS = (9, 10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 52, 60, 70, 71, 72, 80, 81, 99)
GROUND_IDS = (40, 44, 48, 49, 60, 72)  # road, parking, sidewalk, other-ground, lane-marking, terrain
# Classes that can move (the ``movable`` oracle's, and semantic-movable's with MOVING_IDS).
MOVABLE_CLASSES: dict[str, int] = {
    "car": 10, "bicycle": 11, "bus": 13, "motorcycle": 15, "truck": 18, "other-vehicle": 20,
    "person": 30, "bicyclist": 31, "motorcyclist": 32,
}

# LiDAR-MOS's label files (and the official MOS submission): 9 static, 251 moving, no semantic class.
LIDAR_MOS_STATIC, LIDAR_MOS_MOVING = 9, 251
MOS_ONLY_IDS = frozenset({0, 1, LIDAR_MOS_STATIC, LIDAR_MOS_MOVING})  # what such files can hold

# semantic-kitti.yaml's learning_map (raw id -> training class; moving-* fold into their static
# class) and learning_map_inv (class -> raw id), and the 20 classes' names.
LEARNING_MAP: dict[int, int] = {
    0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6, 31: 7, 32: 8, 40: 9, 44: 10, 48: 11,
    49: 12, 50: 13, 51: 14, 52: 0, 60: 9, 70: 15, 71: 16, 72: 17, 80: 18, 81: 19, 99: 0, 252: 1, 253: 7,
    254: 6, 255: 8, 256: 5, 257: 5, 258: 4, 259: 5,
}
LEARNING_MAP_INV: dict[int, int] = {
    0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 31, 8: 32, 9: 40, 10: 44, 11: 48, 12: 49, 13: 50, 14: 51,
    15: 70, 16: 71, 17: 72, 18: 80, 19: 81,
}
CLASS_NAMES = ("unlabeled", "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist",
               "motorcyclist", "road", "parking", "sidewalk", "other-ground", "building", "fence", "vegetation",
               "trunk", "terrain", "pole", "traffic-sign")


def name(label_id: int) -> str:
    """The SemanticKITTI name of a raw id, or ``id N`` for an id it does not define."""
    return LABEL_NAMES.get(int(label_id), f"id {int(label_id)}")


def folded(label_id: int) -> int:
    """The static class of a raw id (moving ids fold into their class; others unchanged)."""
    return MOVING_TO_STATIC.get(int(label_id), int(label_id))
