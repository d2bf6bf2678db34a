"""Semantic categories and room types shared by the simulator and the robots.

The ids are part of the wire format (semantic frames carry them), so the order
here is fixed: append new categories at the end.
"""

from __future__ import annotations

# Structural classes first, then object categories.
VOID = 0
WALL = 1
FLOOR = 2
ROBOT = 3

STRUCTURAL: tuple[str, ...] = ("void", "wall", "floor", "robot")

OBJECT_CATEGORIES: tuple[str, ...] = (
    "chair",
    "bed",
    "plant",
    "toilet",
    "tv_monitor",
    "sofa",
    "sink",
    "bathtub",
    "refrigerator",
    "oven",
    "microwave",
    "dining_table",
    "desk",
    "laptop",
    "bookshelf",
    "nightstand",
    "wardrobe",
    "washing_machine",
    "cabinet",
    "coffee_table",
)

ALL_CLASSES: tuple[str, ...] = STRUCTURAL + OBJECT_CATEGORIES
CATEGORY_ID: dict[str, int] = {name: i for i, name in enumerate(ALL_CLASSES)}
FIRST_OBJECT_ID = len(STRUCTURAL)

# The six HM3D ObjectNav categories: goals are drawn from these first.
HM3D_CATEGORIES: tuple[str, ...] = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")

ROOM_TYPES: tuple[str, ...] = (
    "living_room",
    "kitchen",
    "dining_room",
    "bedroom",
    "bathroom",
    "office",
    "hallway",
)
