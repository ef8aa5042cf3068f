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
        """A scene from its dict (`to_dict`; the reader validates a file's types first, `schema.SCENE`), its
        references checked: ids unique, rooms non-empty rectangles, each door joining two different rooms
        of the scene, each object in one (a WorldError names the entry and field)."""
        from ..errors import WorldError

        where = f"scene of scan {d['scan']}"

        def unique(what: str, entries) -> None:
            seen: set = set()
            for x in entries:
                if x["id"] in seen:
                    raise WorldError(f"{where}: {what} id {x['id']!r} is given twice")
                seen.add(x["id"])

        for what in ("room", "door", "object"):
            unique(what, d[what + "s"])
        rooms = [Room(r["id"], r["type"], r["floor"], float(r["x0"]), float(r["y0"]), float(r["x1"]), float(r["y1"]))
                 for r in d["rooms"]]
        for r in rooms:
            if not (r.x0 < r.x1 and r.y0 < r.y1):
                raise WorldError(f"{where}: room {r.id!r} is not a rectangle (x0 < x1 and y0 < y1)")
        ids = {r.id for r in rooms}
        for x in d["doors"]:
            a, b = x["rooms"]
            if a == b or a not in ids or b not in ids:
                raise WorldError(f"{where}: door {x['id']!r} field 'rooms' must name two different rooms of the "
                                 f"scene, not {list(x['rooms'])!r}")
        for o in d["objects"]:
            if o["room"] not in ids:
                raise WorldError(f"{where}: object {o['id']!r} field 'room' names no room of the scene ({o['room']!r})")
        return cls(
            scan=d["scan"], rooms=rooms,
            doors=[Door(x["id"], (x["rooms"][0], x["rooms"][1]), tuple(float(v) for v in x["position"]),
                        float(x.get("width", 0.9)), x.get("kind", "door")) for x in d["doors"]],
            objects=[SceneObject(o["id"], o["type"], o["room"], tuple(float(v) for v in o["position"]),
                                 tuple(float(v) for v in o.get("size", (0.5, 0.5, 0.5))), o.get("colour"),
                                 o.get("material")) for o in d["objects"]],
        )
