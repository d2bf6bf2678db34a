"""Object-room co-occurrence priors: how likely a room of each type is to hold
at least one object of a category, from everyday knowledge of homes. Every
category the simulator places has a row; "unknown" rooms get the mean."""

from __future__ import annotations

from camon.protocol.categories import OBJECT_CATEGORIES, ROOM_TYPES

_TABLE: dict[str, dict[str, float]] = {
    #                living  kitchen dining  bedroom bath    office  hallway
    "chair":         dict(zip(ROOM_TYPES, (0.50, 0.20, 0.95, 0.30, 0.02, 0.90, 0.05), strict=True)),
    "bed":           dict(zip(ROOM_TYPES, (0.02, 0.00, 0.00, 0.98, 0.00, 0.03, 0.00), strict=True)),
    "plant":         dict(zip(ROOM_TYPES, (0.70, 0.20, 0.45, 0.30, 0.10, 0.45, 0.45), strict=True)),
    "toilet":        dict(zip(ROOM_TYPES, (0.00, 0.00, 0.00, 0.01, 0.95, 0.00, 0.00), strict=True)),
    "tv_monitor":    dict(zip(ROOM_TYPES, (0.85, 0.05, 0.05, 0.35, 0.00, 0.25, 0.01), strict=True)),
    "sofa":          dict(zip(ROOM_TYPES, (0.95, 0.01, 0.02, 0.05, 0.00, 0.05, 0.02), strict=True)),
    "sink":          dict(zip(ROOM_TYPES, (0.00, 0.85, 0.02, 0.01, 0.95, 0.00, 0.00), strict=True)),
    "bathtub":       dict(zip(ROOM_TYPES, (0.00, 0.00, 0.00, 0.01, 0.60, 0.00, 0.00), strict=True)),
    "refrigerator":  dict(zip(ROOM_TYPES, (0.01, 0.95, 0.05, 0.00, 0.00, 0.00, 0.01), strict=True)),
    "oven":          dict(zip(ROOM_TYPES, (0.00, 0.90, 0.01, 0.00, 0.00, 0.00, 0.00), strict=True)),
    "microwave":     dict(zip(ROOM_TYPES, (0.01, 0.85, 0.05, 0.00, 0.00, 0.02, 0.00), strict=True)),
    "dining_table":  dict(zip(ROOM_TYPES, (0.15, 0.30, 0.98, 0.00, 0.00, 0.02, 0.00), strict=True)),
    "desk":          dict(zip(ROOM_TYPES, (0.05, 0.00, 0.01, 0.25, 0.00, 0.98, 0.02), strict=True)),
    "laptop":        dict(zip(ROOM_TYPES, (0.10, 0.02, 0.05, 0.20, 0.00, 0.85, 0.00), strict=True)),
    "bookshelf":     dict(zip(ROOM_TYPES, (0.40, 0.01, 0.05, 0.15, 0.00, 0.80, 0.20), strict=True)),
    "nightstand":    dict(zip(ROOM_TYPES, (0.01, 0.00, 0.00, 0.80, 0.00, 0.00, 0.00), strict=True)),
    "wardrobe":      dict(zip(ROOM_TYPES, (0.02, 0.00, 0.00, 0.70, 0.01, 0.02, 0.05), strict=True)),
    "washing_machine": dict(zip(ROOM_TYPES, (0.00, 0.10, 0.00, 0.00, 0.30, 0.00, 0.15), strict=True)),
    "cabinet":       dict(zip(ROOM_TYPES, (0.80, 0.75, 0.40, 0.35, 0.10, 0.35, 0.30), strict=True)),
    "coffee_table":  dict(zip(ROOM_TYPES, (0.70, 0.00, 0.02, 0.02, 0.00, 0.02, 0.01), strict=True)),
}

assert set(_TABLE) == set(OBJECT_CATEGORIES), "every simulator category needs a prior"


def prior(category: str, room_type: str) -> float:
    """P(a room of this type holds a `category`); the mean over types for an
    unknown type, 0 for an unknown category."""
    row = _TABLE.get(category)
    if row is None:
        return 0.0
    if room_type in row:
        return row[room_type]
    return sum(row.values()) / len(row)


def likely_rooms(category: str) -> list[str]:
    """Room types, most likely first."""
    row = _TABLE.get(category, {})
    return sorted(row, key=lambda t: -row[t])
