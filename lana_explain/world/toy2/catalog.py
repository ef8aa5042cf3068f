"""What toy houses v2 are made of: room types, furniture with attributes, surfaces, clutter.

Objects overlap across room types on purpose (a desk in an office or a bedroom, a sink in a kitchen,
a bathroom or a laundry room, a tv in a living room or a bedroom), so that a room is recognised from
the combination of what is in it, never from a single cue.
"""
from __future__ import annotations

__all__ = ["ROOM_TYPES", "OBJECTS", "FURNITURE", "CLUTTER", "FLOORINGS", "WALL_COLOURS", "COLOURS", "MATERIALS",
           "LANDMARK_MIN_SALIENCE", "size_word"]

ROOM_TYPES = ("bedroom", "bathroom", "kitchen", "dining room", "living room", "hallway", "landing", "office",
              "laundry room", "closet", "entryway", "family room", "study", "stairs")

# type -> (width, depth, height, placement, salience, colours, materials)
OBJECTS: dict[str, tuple[float, float, float, str, float, tuple[str, ...], tuple[str, ...]]] = {
    "bed": (1.6, 2.0, 0.6, "wall", 1.0, ("white", "blue", "grey", "beige"), ("wooden", "metal")),
    "nightstand": (0.5, 0.4, 0.6, "wall", 0.45, ("white", "brown", "black"), ("wooden",)),
    "wardrobe": (1.2, 0.6, 2.0, "wall", 0.8, ("white", "brown", "black"), ("wooden",)),
    "dresser": (1.2, 0.5, 0.9, "wall", 0.6, ("white", "brown"), ("wooden",)),
    "desk": (1.4, 0.7, 0.75, "wall", 0.9, ("white", "brown", "black"), ("wooden", "glass", "metal")),
    "chair": (0.5, 0.5, 0.9, "center", 0.5, ("black", "red", "white", "brown"), ("wooden", "leather", "metal")),
    "lamp": (0.4, 0.4, 1.6, "corner", 0.45, ("white", "black", "gold"), ("metal", "glass")),
    "mirror": (0.8, 0.1, 1.0, "wall", 0.5, ("gold", "silver", "black"), ("glass",)),
    "plant": (0.5, 0.5, 1.0, "corner", 0.6, ("green",), ("ceramic",)),
    "rug": (2.0, 1.4, 0.02, "center", 0.4, ("red", "blue", "grey", "beige"), ("wool",)),
    "painting": (1.0, 0.05, 0.8, "wall", 0.5, ("blue", "red", "yellow", "green"), ("framed",)),
    "toilet": (0.5, 0.7, 0.8, "wall", 0.9, ("white",), ("ceramic",)),
    "sink": (0.7, 0.5, 0.9, "wall", 0.8, ("white", "silver"), ("ceramic", "marble", "metal")),
    "bathtub": (1.7, 0.8, 0.6, "wall", 1.0, ("white",), ("ceramic",)),
    "shower": (0.9, 0.9, 2.1, "corner", 0.9, ("white", "grey"), ("glass", "tiled")),
    "towel rack": (0.7, 0.1, 1.2, "wall", 0.4, ("silver",), ("metal",)),
    "fridge": (0.8, 0.7, 1.9, "wall", 1.0, ("white", "silver", "black"), ("metal",)),
    "stove": (0.8, 0.6, 0.9, "wall", 0.9, ("black", "silver", "white"), ("metal",)),
    "counter": (2.0, 0.6, 0.9, "wall", 0.8, ("white", "grey", "black"), ("marble", "wooden", "stone")),
    "cabinet": (1.0, 0.5, 1.8, "wall", 0.6, ("white", "brown", "grey"), ("wooden",)),
    "island": (1.8, 0.9, 0.9, "center", 0.9, ("white", "grey", "brown"), ("marble", "wooden", "stone")),
    "table": (1.8, 1.0, 0.75, "center", 1.0, ("brown", "white", "black"), ("wooden", "glass", "marble")),
    "sideboard": (1.6, 0.5, 0.9, "wall", 0.6, ("brown", "white"), ("wooden",)),
    "sofa": (2.2, 0.9, 0.85, "wall", 1.0, ("grey", "brown", "blue", "white", "black"), ("leather", "fabric")),
    "armchair": (0.9, 0.9, 0.9, "corner", 0.7, ("red", "brown", "grey", "blue"), ("leather", "fabric")),
    "coffee table": (1.1, 0.6, 0.45, "center", 0.6, ("brown", "white", "black"), ("wooden", "glass")),
    "tv": (1.3, 0.2, 0.8, "wall", 0.8, ("black",), ("metal",)),
    "fireplace": (1.5, 0.5, 1.2, "wall", 0.9, ("white", "grey", "red"), ("stone", "brick", "marble")),
    "bookshelf": (1.0, 0.4, 2.0, "wall", 0.8, ("brown", "white", "black"), ("wooden",)),
    "piano": (1.5, 0.6, 1.3, "wall", 0.9, ("black", "brown", "white"), ("wooden",)),
    "bench": (1.4, 0.5, 0.5, "wall", 0.6, ("brown", "white", "black"), ("wooden", "metal")),
    "coat rack": (0.5, 0.5, 1.8, "corner", 0.5, ("black", "brown"), ("metal", "wooden")),
    "washing machine": (0.6, 0.6, 0.85, "wall", 1.0, ("white", "silver"), ("metal",)),
    "dryer": (0.6, 0.6, 0.85, "wall", 0.8, ("white", "silver"), ("metal",)),
    "shelves": (1.4, 0.5, 2.0, "wall", 0.7, ("white", "brown", "grey"), ("wooden", "metal")),
    "boxes": (1.0, 0.8, 0.8, "corner", 0.5, ("brown",), ("cardboard",)),
    "vase": (0.4, 0.4, 0.9, "corner", 0.45, ("blue", "white", "red"), ("glass", "ceramic")),
    "clock": (0.5, 0.3, 1.9, "wall", 0.5, ("brown", "gold"), ("wooden", "metal")),
    "stairs": (2.4, 4.0, 3.0, "center", 1.0, ("brown", "white", "grey"), ("wooden", "stone")),
    "railing": (2.4, 0.1, 1.0, "wall", 0.5, ("white", "black"), ("wooden", "metal")),
}

# room type -> (object type, probability, max count); probability 1 = always present
FURNITURE: dict[str, list[tuple[str, float, int]]] = {
    "bedroom": [("bed", 1, 1), ("nightstand", 0.7, 2), ("wardrobe", 0.5, 1), ("dresser", 0.4, 1), ("desk", 0.3, 1),
                ("chair", 0.3, 1), ("tv", 0.2, 1), ("lamp", 0.5, 1), ("mirror", 0.3, 1), ("plant", 0.2, 1),
                ("rug", 0.3, 1), ("painting", 0.4, 1), ("bookshelf", 0.2, 1), ("armchair", 0.2, 1)],
    "bathroom": [("toilet", 1, 1), ("sink", 1, 1), ("bathtub", 0.5, 1), ("shower", 0.6, 1), ("mirror", 0.8, 1),
                 ("towel rack", 0.5, 1), ("cabinet", 0.3, 1), ("plant", 0.15, 1)],
    "kitchen": [("fridge", 1, 1), ("stove", 0.9, 1), ("counter", 1, 1), ("sink", 0.8, 1), ("cabinet", 0.6, 1),
                ("island", 0.4, 1), ("table", 0.3, 1), ("chair", 0.3, 2), ("plant", 0.2, 1), ("clock", 0.2, 1)],
    "dining room": [("table", 1, 1), ("chair", 1, 2), ("sideboard", 0.5, 1), ("painting", 0.5, 1),
                    ("plant", 0.4, 1), ("lamp", 0.3, 1), ("vase", 0.3, 1), ("clock", 0.2, 1), ("rug", 0.3, 1)],
    "living room": [("sofa", 1, 1), ("coffee table", 0.7, 1), ("tv", 0.7, 1), ("armchair", 0.6, 2),
                    ("fireplace", 0.4, 1), ("bookshelf", 0.4, 1), ("piano", 0.25, 1), ("plant", 0.5, 1),
                    ("lamp", 0.5, 1), ("rug", 0.4, 1), ("painting", 0.4, 1), ("vase", 0.3, 1)],
    "family room": [("sofa", 1, 1), ("tv", 0.9, 1), ("armchair", 0.5, 1), ("table", 0.4, 1), ("chair", 0.4, 2),
                    ("bookshelf", 0.3, 1), ("piano", 0.2, 1), ("rug", 0.4, 1), ("lamp", 0.4, 1)],
    "hallway": [("plant", 0.4, 1), ("painting", 0.5, 2), ("bench", 0.3, 1), ("coat rack", 0.2, 1),
                ("lamp", 0.2, 1), ("vase", 0.3, 1), ("clock", 0.2, 1), ("sideboard", 0.2, 1)],
    "landing": [("plant", 0.4, 1), ("painting", 0.5, 1), ("bench", 0.3, 1), ("vase", 0.3, 1), ("armchair", 0.2, 1)],
    "office": [("desk", 1, 1), ("chair", 0.9, 1), ("bookshelf", 0.7, 1), ("shelves", 0.3, 1), ("lamp", 0.4, 1),
               ("plant", 0.3, 1), ("armchair", 0.2, 1), ("painting", 0.3, 1)],
    "study": [("desk", 1, 1), ("bookshelf", 1, 2), ("armchair", 0.5, 1), ("chair", 0.6, 1), ("lamp", 0.5, 1),
              ("piano", 0.15, 1), ("clock", 0.3, 1)],
    "laundry room": [("washing machine", 1, 1), ("dryer", 0.8, 1), ("sink", 0.5, 1), ("shelves", 0.5, 1),
                     ("cabinet", 0.4, 1), ("boxes", 0.3, 1)],
    "closet": [("shelves", 1, 1), ("boxes", 0.4, 1), ("mirror", 0.3, 1)],
    "entryway": [("bench", 0.7, 1), ("coat rack", 0.7, 1), ("mirror", 0.5, 1), ("plant", 0.5, 1),
                 ("sideboard", 0.3, 1), ("vase", 0.3, 1), ("clock", 0.2, 1)],
}

# small things strewn anywhere: part of the scene and of the views, never a landmark
CLUTTER = ("books", "shoes", "bag", "cup", "bottle", "toy", "cushion", "basket", "box", "towel")
CLUTTER_SIZE = 0.3
LANDMARK_MIN_SALIENCE = 0.45

FLOORINGS: dict[str, tuple[str, ...]] = {   # room type -> floor materials it may have
    "bathroom": ("tiled", "marble", "stone"), "kitchen": ("tiled", "wooden", "stone", "marble"),
    "laundry room": ("tiled", "concrete"), "entryway": ("tiled", "wooden", "stone", "marble"),
    "closet": ("carpet", "wooden"),
}
DEFAULT_FLOORINGS = ("wooden", "carpet", "tiled")
WALL_COLOURS = ("white", "beige", "grey", "blue", "green", "yellow")
COLOURS = tuple(sorted({c for v in OBJECTS.values() for c in v[5]} | set(WALL_COLOURS)))
MATERIALS = tuple(sorted({m for v in OBJECTS.values() for m in v[6]}
                         | {m for v in FLOORINGS.values() for m in v} | set(DEFAULT_FLOORINGS)))


def size_word(obj_type: str, size: tuple[float, float, float]) -> str | None:
    """"large" / "small" when an object's footprint is 15% above / below its type's nominal one."""
    if obj_type not in OBJECTS:
        return None
    w, d = OBJECTS[obj_type][:2]
    r = (size[0] * size[1]) / (w * d)
    return "large" if r > 1.15 ** 2 else ("small" if r < 0.85 ** 2 else None)
