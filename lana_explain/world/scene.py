"""Geometry of a house where the world has it (toy houses): floors, rooms, doors, objects.

Real R2R scans have no geometry here (`World.scene(scan)` returns None). Rooms are axis-aligned
rectangles on a floor; positions are metres, z up; the floor of level f lies at z = f x FLOOR_HEIGHT.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["Room", "Door", "SceneObject", "Scene", "FLOOR_HEIGHT", "CAMERA_HEIGHT"]

FLOOR_HEIGHT = 3.0
CAMERA_HEIGHT = 1.5


@dataclass(frozen=True)
class Room:
    id: str
    type: str                     # "bedroom", "kitchen", ...
    floor: int
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def center(self) -> np.ndarray:
        return np.array([(self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2, self.floor * FLOOR_HEIGHT])

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return self.x0 - margin <= x <= self.x1 + margin and self.y0 - margin <= y <= self.y1 + margin


@dataclass(frozen=True)
class Door:
    id: str
    rooms: tuple[str, str]        # the two room ids it joins
    position: tuple[float, float, float]   # centre of the opening, floor level z
    width: float = 0.9
    kind: str = "door"            # "door", "opening" or "stairs"


@dataclass(frozen=True)
class SceneObject:
    id: str
    type: str                     # "bed", "sofa", ...
    room: str                     # room id
    position: tuple[float, float, float]   # centre, metres
    size: tuple[float, float, float] = (0.5, 0.5, 0.5)
    colour: str | None = None     # "white", ... (toy houses v2)
    material: str | None = None   # "wooden", ... (toy houses v2)

    def to_dict(self) -> dict:
        """Fields as a dict; attributes that are None are left out (v1 scenes keep their layout)."""
        return {k: v for k, v in asdict(self).items() if v is not None or k not in ("colour", "material")}


@dataclass
class Scene:
    scan: str
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    objects: list[SceneObject] = field(default_factory=list)

    @property
    def floors(self) -> list[int]:
        return sorted({r.floor for r in self.rooms})

    def room(self, room_id: str) -> Room:
        for r in self.rooms:
            if r.id == room_id:
                return r
        from ..errors import WorldError

        raise WorldError(f"scan {self.scan}: no room {room_id!r}")

    def room_at(self, position) -> Room | None:
        """The room containing a point (camera, object or floor height all map to their floor)."""
        x, y, z = (float(v) for v in position)
        floor = int(np.floor(z / FLOOR_HEIGHT + 1e-6))
        for r in self.rooms:
            if r.floor == floor and r.contains(x, y):
                return r
        return None

    def objects_in(self, room_id: str) -> list[SceneObject]:
        return [o for o in self.objects if o.room == room_id]

    def to_dict(self) -> dict:
        return {"scan": self.scan, "rooms": [asdict(r) for r in self.rooms],
                "doors": [asdict(d) for d in self.doors], "objects": [o.to_dict() for o in self.objects]}

    @classmethod
    def from_dict(cls, d: dict) -> "Scene":
        return cls(
            scan=d["scan"],
            rooms=[Room(**r) for r in d["rooms"]],
            doors=[Door(**{**x, "rooms": tuple(x["rooms"]), "position": tuple(x["position"])}) for x in d["doors"]],
            objects=[SceneObject(**{**o, "position": tuple(o["position"]), "size": tuple(o["size"])})
                     for o in d["objects"]],
        )
