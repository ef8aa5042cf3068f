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
        """A scene from its dict, checked: ids unique strings, rooms non-empty rectangles, doors joining two
        of its rooms, objects in one, coordinates finite (a WorldError names the entry and field)."""
        from ..errors import WorldError

        if not isinstance(d, dict):
            raise WorldError(f"a scene must be an object, not a {type(d).__name__}")
        scan = d.get("scan")
        if not isinstance(scan, str) or not scan:
            raise WorldError(f"scene: field 'scan' must be a non-empty string, not {scan!r}")
        where = f"scene of scan {scan}"
        lists = {}
        for key in ("rooms", "doors", "objects"):
            v = d.get(key)
            if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
                raise WorldError(f"{where}: field {key!r} must be a list of objects")
            lists[key] = v

        def number(entry, what, field_, value, positive=False):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
                    or (positive and value <= 0):
                kind = "a positive finite number" if positive else "a finite number"
                raise WorldError(f"{where}: {what} {entry!r} field {field_!r} must be {kind}, not {value!r}")
            return float(value)

        def triple(entry, what, field_, value, positive=False):
            if not isinstance(value, (list, tuple)) or len(value) != 3:
                raise WorldError(f"{where}: {what} {entry!r} field {field_!r} must be 3 numbers, not {value!r}")
            return tuple(number(entry, what, field_, v, positive) for v in value)

        fields = {"room": {"id", "type", "floor", "x0", "y0", "x1", "y1"},
                  "door": {"id", "rooms", "position", "width", "kind"},
                  "object": {"id", "type", "room", "position", "size", "colour", "material"}}

        def ident(what, x, ids):
            i = x.get("id")
            extra = sorted(set(x) - fields[what], key=str)
            if extra:
                raise WorldError(f"{where}: a {what} ({i!r}) has unknown fields {extra}")
            if not isinstance(i, str) or not i:
                raise WorldError(f"{where}: a {what} has no string 'id' ({i!r})")
            if i in ids:
                raise WorldError(f"{where}: {what} id {i!r} is given twice")
            ids.add(i)
            return i

        def text(entry, what, field_, value, optional=False):
            if value is None and optional:
                return None
            if not isinstance(value, str) or not value:
                raise WorldError(f"{where}: {what} {entry!r} field {field_!r} must be a non-empty string, not {value!r}")
            return value

        rooms, ids = [], set()
        for r in lists["rooms"]:
            i = ident("room", r, ids)
            floor = r.get("floor")
            if isinstance(floor, bool) or not isinstance(floor, int):
                raise WorldError(f"{where}: room {i!r} field 'floor' must be an integer, not {floor!r}")
            x0, y0, x1, y1 = (number(i, "room", k, r.get(k)) for k in ("x0", "y0", "x1", "y1"))
            if not (x0 < x1 and y0 < y1):
                raise WorldError(f"{where}: room {i!r} is not a rectangle (x0 < x1 and y0 < y1)")
            rooms.append(Room(i, text(i, "room", "type", r.get("type")), floor, x0, y0, x1, y1))
        room_ids = {r.id for r in rooms}
        doors, ids = [], set()
        for x in lists["doors"]:
            i = ident("door", x, ids)
            joined = x.get("rooms")
            if not isinstance(joined, (list, tuple)) or len(joined) != 2 or not all(isinstance(j, str) for j in joined) \
                    or joined[0] == joined[1] or not set(joined) <= room_ids:
                raise WorldError(f"{where}: door {i!r} field 'rooms' must name two different rooms of the scene, "
                                 f"not {joined!r}")
            kind = x.get("kind", "door")
            if kind not in ("door", "opening", "stairs"):
                raise WorldError(f"{where}: door {i!r} field 'kind' must be door, opening or stairs, not {kind!r}")
            doors.append(Door(i, (joined[0], joined[1]), triple(i, "door", "position", x.get("position")),
                              number(i, "door", "width", x.get("width", 0.9), positive=True), kind))
        objects, ids = [], set()
        for o in lists["objects"]:
            i = ident("object", o, ids)
            room = o.get("room")
            if room not in room_ids:
                raise WorldError(f"{where}: object {i!r} field 'room' names no room of the scene ({room!r})")
            objects.append(SceneObject(i, text(i, "object", "type", o.get("type")), room,
                                       triple(i, "object", "position", o.get("position")),
                                       triple(i, "object", "size", o.get("size", (0.5, 0.5, 0.5)), positive=True),
                                       text(i, "object", "colour", o.get("colour"), optional=True),
                                       text(i, "object", "material", o.get("material"), optional=True)))
        return cls(scan=scan, rooms=rooms, doors=doors, objects=objects)
