"""Run-time generator of the four-room Doom scenario (a UDMF PWAD written from Python).

The map is four square rooms in a 2x2 grid. Neighbouring rooms are joined by a
door sector that starts closed; the agent opens it with ``USE`` from either side
(each door has one ``Door_Raise``/``Door_Open`` line facing each room). The goal is
a ``CustomInventory`` item defined in a ``DECORATE`` lump of the same WAD: picking
it up counts an item (``ITEMCOUNT``) and ends the map (``Exit_Normal``). The item
is not placed in the map: :class:`~torchrl_sosf.envs.doom.DoomEnv` summons it at a
random point of a spawn region at every reset, and warps the player to another.

The WAD holds no node lumps: ViZDoom (ZDoom) builds them when it loads the map.
The content is a pure function of the layout parameters, so the file name carries
a hash of the content and a cache directory can be shared between processes.

Coordinates are Doom map units, ``x`` east and ``y`` north; room 0 is south-west,
room 1 south-east, room 2 north-west and room 3 north-east.
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torchrl_sosf._validation import check_int
from torchrl_sosf.envs.options import DOOR_MODES

__all__ = [
    "GOAL_CLASS",
    "Rect",
    "Room",
    "Door",
    "FourRoomsLayout",
    "four_rooms_layout",
    "DOOR_MODES",
    "build_textmap",
    "build_decorate",
    "build_wad_bytes",
    "default_cache_dir",
    "generate_four_rooms_wad",
    "BuiltinScenario",
    "SCENARIOS",
]

GOAL_CLASS = "SOSFGoal"
"""DECORATE class name of the goal item (``summon SOSFGoal`` in the console)."""

CACHE_ENV_VAR = "TORCHRL_SOSF_DOOM_CACHE"

# One wall texture and floor flat per room, so that the rooms can be told apart.
_ROOM_WALLS = ("STARTAN3", "BROWN1", "GRAY1", "STONE2")
_ROOM_FLOORS = ("FLOOR4_8", "FLOOR5_1", "FLAT1", "FLOOR0_1")
_ROOM_NAMES = ("south-west", "south-east", "north-west", "north-east")
_CEILING = "CEIL3_5"
_DOOR_TEXTURE = "BIGDOOR2"
_DOOR_TRACK = "DOORTRAK"
_DOOR_FLAT = "FLAT23"

# Linedef specials (Hexen/ZDoom numbering).
_DOOR_RAISE = 12  # Door_Raise(tag, speed, delay, lighttag): opens, waits, closes.
_DOOR_OPEN = 11  # Door_Open(tag, speed, lighttag): opens and stays open.


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle ``[x0, x1] x [y0, y1]`` in map units.

    Examples:
        >>> r = Rect(0, 0, 512, 256)
        >>> r.width, r.height, r.center
        (512, 256, (256.0, 128.0))
        >>> r.contains(512, 100), r.contains(513, 100), r.contains(513, 100, tol=1)
        (True, False, True)
    """

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    def contains(self, x: float, y: float, tol: float = 0.0) -> bool:
        return self.x0 - tol <= x <= self.x1 + tol and self.y0 - tol <= y <= self.y1 + tol


@dataclass(frozen=True)
class Room:
    """One room: its floor rectangle, the region where spawns are drawn, its look.

    Examples:
        >>> room = four_rooms_layout().rooms[0]
        >>> room.index, room.rect, room.spawn
        (0, Rect(x0=0, y0=0, x1=512, y1=512), Rect(x0=64, y0=64, x1=448, y1=448))
    """

    index: int
    name: str
    rect: Rect
    spawn: Rect
    wall_texture: str
    floor_flat: str


@dataclass(frozen=True)
class Door:
    """A door sector between ``rooms[0]`` and ``rooms[1]``.

    ``axis`` is the direction one walks through it: ``"x"`` (east-west door) or
    ``"y"`` (north-south door).

    Examples:
        >>> door = four_rooms_layout().doors[0]  # in the wall between rooms 0 and 1
        >>> door.rooms, door.axis, door.rect
        ((0, 1), 'x', Rect(x0=512, y0=192, x1=544, y1=320))
    """

    index: int
    rooms: tuple[int, int]
    rect: Rect
    axis: str


@dataclass(frozen=True)
class FourRoomsLayout:
    """Geometry and parameters of the generated four-room map.

    Build it with :func:`four_rooms_layout`.

    Examples:
        >>> layout = four_rooms_layout()
        >>> layout.bounds  # 2 x 2 rooms of 512 with 32-unit walls
        Rect(x0=0, y0=0, x1=1056, y1=1056)
        >>> layout.room_of(800, 100), layout.room_of(528, 256)  # room 1; inside a door
        (1, None)
        >>> len(layout.spawn_regions), layout.player_start
        (4, (256.0, 256.0))
    """

    room_size: int
    wall: int
    door_width: int
    spawn_margin: int
    ceiling: int
    door_mode: str
    door_speed: int
    door_delay: int
    light: int
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    player_start: tuple[float, float]

    @property
    def spawn_regions(self) -> tuple[Rect, ...]:
        """Per-room rectangles where the agent and the goal item are spawned."""
        return tuple(r.spawn for r in self.rooms)

    @property
    def bounds(self) -> Rect:
        xs = [r.rect.x0 for r in self.rooms] + [r.rect.x1 for r in self.rooms]
        ys = [r.rect.y0 for r in self.rooms] + [r.rect.y1 for r in self.rooms]
        return Rect(min(xs), min(ys), max(xs), max(ys))

    def room_of(self, x: float, y: float) -> int | None:
        """Index of the room containing ``(x, y)``, or ``None`` (door or wall)."""
        for room in self.rooms:
            if room.rect.contains(x, y):
                return room.index
        return None

    def path_distance(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        """Walking distance from ``a`` to ``b``: straight within a room, else through
        the centres of the doors on the shortest route (Dijkstra over the doors).

        A spawn curriculum on this distance puts the goal behind a door only when the
        agent spawns near that door; the straight-line distance ignores the walls.

        Examples:
            >>> layout = four_rooms_layout()
            >>> layout.path_distance((100, 100), (400, 500))  # one room: a straight line
            500.0
            >>> layout.path_distance((428, 256), (628, 256))  # through the door at (528, 256)
            200.0
            >>> round(layout.path_distance((428, 100), (628, 100)), 1)  # not 200 through the wall
            370.6
            >>> round(layout.path_distance((256, 256), (800, 800)), 1)  # two doors
            928.7
            >>> layout.path_distance((528, 600), (100, 100))
            Traceback (most recent call last):
            ...
            ValueError: path_distance: (528, 600) is in no room (a wall or a door)
        """
        rooms = []
        for point in (a, b):
            room = self.room_of(*point)
            if room is None:
                raise ValueError(f"path_distance: {tuple(point)} is in no room (a wall or a door)")
            rooms.append(room)
        if rooms[0] == rooms[1]:
            return math.dist(a, b)
        # Dijkstra from a over the door centres; a door joins its two rooms
        centres = [door.rect.center for door in self.doors]
        best = {
            i: math.dist(a, centres[i]) for i, d in enumerate(self.doors) if rooms[0] in d.rooms
        }
        done: set[int] = set()
        result = math.inf
        while len(done) < len(best):
            i = min((k for k in best if k not in done), key=best.__getitem__)
            done.add(i)
            if rooms[1] in self.doors[i].rooms:
                result = min(result, best[i] + math.dist(centres[i], b))
            for j, other in enumerate(self.doors):
                if j != i and set(other.rooms) & set(self.doors[i].rooms):
                    step = best[i] + math.dist(centres[i], centres[j])
                    if step < best.get(j, math.inf):
                        best[j] = step
        return result


def four_rooms_layout(
    room_size: int = 512,
    wall: int = 32,
    door_width: int = 128,
    spawn_margin: int = 64,
    ceiling: int = 128,
    door_mode: str = "raise",
    door_speed: int = 64,
    door_delay: int = 150,
    light: int = 192,
) -> FourRoomsLayout:
    """Layout of the four-room map.

    Args:
        room_size: side of each square room (map units).
        wall: thickness of the walls between rooms, i.e. the depth of a door.
        door_width: width of the door openings.
        spawn_margin: distance between a spawn region and the room walls.
        ceiling: ceiling height of the rooms.
        door_mode: ``"raise"`` (``Door_Raise``: the door closes again after
            ``door_delay`` tics), ``"open"`` (``Door_Open``: stays open once used) or
            ``"none"`` (no door: an open doorway, a control for the doors' part in the
            task's difficulty; the paper's doors have to be opened).
        door_speed: door speed in 1/8 map units per tic.
        door_delay: tics a raised door waits before closing (``"raise"`` only).
        light: sector light level (0-255).

    Examples:
        >>> layout = four_rooms_layout(room_size=384, door_width=96)
        >>> [r.name for r in layout.rooms] == [r.name for r in four_rooms_layout().rooms]
        True
        >>> layout.doors[2].rect  # between rooms 0 and 2, centred on the wall
        Rect(x0=144, y0=384, x1=240, y1=416)
        >>> four_rooms_layout(door_mode="slide")
        Traceback (most recent call last):
        ...
        ValueError: door_mode must be one of 'raise', 'open', 'none'; got 'slide'
    """
    check_int("room_size", room_size, 256, 4096)
    check_int("wall", wall, 8, 256)
    check_int("door_width", door_width, 64, room_size - 64)
    check_int("spawn_margin", spawn_margin, 56, room_size // 2 - 8)
    check_int("ceiling", ceiling, 64, 1024)
    if door_mode not in DOOR_MODES:
        allowed = ", ".join(repr(m) for m in DOOR_MODES)
        raise ValueError(f"door_mode must be one of {allowed}; got {door_mode!r}")
    check_int("door_speed", door_speed, 1, 255)
    check_int("door_delay", door_delay, 0, 65535)
    check_int("light", light, 0, 255)

    step = room_size + wall
    rooms = []
    for k in range(4):
        i, j = k % 2, k // 2
        x0, y0 = i * step, j * step
        rect = Rect(x0, y0, x0 + room_size, y0 + room_size)
        spawn = Rect(
            x0 + spawn_margin,
            y0 + spawn_margin,
            x0 + room_size - spawn_margin,
            y0 + room_size - spawn_margin,
        )
        rooms.append(Room(k, _ROOM_NAMES[k], rect, spawn, _ROOM_WALLS[k], _ROOM_FLOORS[k]))

    lo = (room_size - door_width) // 2
    hi = lo + door_width
    doors = (
        # room 0 <-> room 1 (south row), walk along x.
        Door(0, (0, 1), Rect(room_size, lo, step, hi), "x"),
        # room 2 <-> room 3 (north row).
        Door(1, (2, 3), Rect(room_size, step + lo, step, step + hi), "x"),
        # room 0 <-> room 2 (west column), walk along y.
        Door(2, (0, 2), Rect(lo, room_size, hi, step), "y"),
        # room 1 <-> room 3 (east column).
        Door(3, (1, 3), Rect(step + lo, room_size, step + hi, step), "y"),
    )
    return FourRoomsLayout(
        room_size=room_size,
        wall=wall,
        door_width=door_width,
        spawn_margin=spawn_margin,
        ceiling=ceiling,
        door_mode=door_mode,
        door_speed=door_speed,
        door_delay=door_delay,
        light=light,
        rooms=tuple(rooms),
        doors=doors,
        player_start=rooms[0].rect.center,
    )


class _MapBuilder:
    """Collects UDMF vertices, sidedefs, linedefs, sectors and things."""

    def __init__(self) -> None:
        self.vertices: list[tuple[int, int]] = []
        self._vindex: dict[tuple[int, int], int] = {}
        self.sidedefs: list[dict] = []
        self.linedefs: list[dict] = []
        self.sectors: list[dict] = []
        self.things: list[dict] = []

    def vertex(self, x: float, y: float) -> int:
        key = (int(round(x)), int(round(y)))
        if key not in self._vindex:
            self._vindex[key] = len(self.vertices)
            self.vertices.append(key)
        return self._vindex[key]

    def sector(self, **fields) -> int:
        self.sectors.append(fields)
        return len(self.sectors) - 1

    def side(self, sector: int, **textures) -> int:
        self.sidedefs.append({"sector": sector, **textures})
        return len(self.sidedefs) - 1

    def line(self, a, b, front: int, back: int | None = None, **fields) -> None:
        """Line from ``a`` to ``b``; the front side is on the right of ``a -> b``."""
        line = {"v1": self.vertex(*a), "v2": self.vertex(*b), "sidefront": front}
        if back is None:
            line["blocking"] = True
        else:
            line["sideback"] = back
            line["twosided"] = True
        line.update(fields)
        self.linedefs.append(line)

    def textmap(self) -> str:
        out = ['namespace = "zdoom";', ""]

        def block(kind: str, index: int, fields: dict) -> None:
            out.append(f"{kind} // {index}")
            out.append("{")
            for key, value in fields.items():
                if isinstance(value, bool):
                    value = "true" if value else "false"
                elif isinstance(value, str):
                    value = f'"{value}"'
                elif isinstance(value, float):
                    value = f"{value:.3f}"
                out.append(f"{key} = {value};")
            out.append("}")
            out.append("")

        for k, t in enumerate(self.things):
            block("thing", k, t)
        for k, (x, y) in enumerate(self.vertices):
            block("vertex", k, {"x": float(x), "y": float(y)})
        for k, ln in enumerate(self.linedefs):
            block("linedef", k, ln)
        for k, sd in enumerate(self.sidedefs):
            block("sidedef", k, sd)
        for k, sc in enumerate(self.sectors):
            block("sector", k, sc)
        return "\n".join(out)


def _room_outline(layout: FourRoomsLayout, room: Room):
    """Clockwise outline of a room as ``(a, b, door_or_None)`` segments.

    Clockwise (seen with y up) puts the room on the right, i.e. the front side.
    Edges are split where a door opens onto them.
    """
    r = room.rect
    corners = [(r.x0, r.y0), (r.x0, r.y1), (r.x1, r.y1), (r.x1, r.y0)]
    segments: list = []
    for c in range(4):
        a, b = corners[c], corners[(c + 1) % 4]
        cuts = []  # (t0, t1, door) along a -> b, t in map units from a.
        for door in layout.doors:
            if room.index not in door.rooms:
                continue
            d = door.rect
            if a[0] == b[0]:  # vertical edge at x = a[0]
                if door.axis == "x" and (d.x0 == a[0] or d.x1 == a[0]):
                    lo, hi = d.y0, d.y1
                    ts = sorted((abs(lo - a[1]), abs(hi - a[1])))
                    cuts.append((ts[0], ts[1], door))
            else:  # horizontal edge at y = a[1]
                if door.axis == "y" and (d.y0 == a[1] or d.y1 == a[1]):
                    lo, hi = d.x0, d.x1
                    ts = sorted((abs(lo - a[0]), abs(hi - a[0])))
                    cuts.append((ts[0], ts[1], door))
        cuts.sort(key=lambda c_: c_[0])
        length = abs(b[0] - a[0]) + abs(b[1] - a[1])
        ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length

        def at(t):
            return (a[0] + ux * t, a[1] + uy * t)

        t = 0.0
        for t0, t1, door in cuts:
            if t0 > t:
                segments.append((at(t), at(t0), None))
            segments.append((at(t0), at(t1), door))
            t = t1
        if t < length:
            segments.append((at(t), b, None))
    return segments


def build_textmap(layout: FourRoomsLayout) -> str:
    """UDMF ``TEXTMAP`` (namespace ``zdoom``) of the four-room map.

    Examples:
        >>> text = build_textmap(four_rooms_layout())
        >>> text.splitlines()[0]
        'namespace = "zdoom";'
        >>> text.count("sector") >= 8  # 4 rooms + 4 doors
        True
    """
    m = _MapBuilder()
    room_sectors = [
        m.sector(
            heightfloor=0,
            heightceiling=layout.ceiling,
            texturefloor=room.floor_flat,
            textureceiling=_CEILING,
            lightlevel=layout.light,
        )
        for room in layout.rooms
    ]
    doorway = layout.door_mode == "none"
    door_sectors = [
        m.sector(
            heightfloor=0,
            heightceiling=layout.ceiling if doorway else 0,  # a doorway, or a closed door
            texturefloor=_DOOR_FLAT,
            textureceiling=_DOOR_FLAT,
            lightlevel=layout.light,
        )
        for _ in layout.doors
    ]
    special: dict[str, Any] = {}  # "none": a plain two-sided line, nothing to use
    if layout.door_mode == "raise":
        special = {
            "special": _DOOR_RAISE,
            "arg0": 0,  # tag 0: the sector on the back of the line
            "arg1": layout.door_speed,
            "arg2": layout.door_delay,
        }
    elif layout.door_mode == "open":
        special = {"special": _DOOR_OPEN, "arg0": 0, "arg1": layout.door_speed}
    if special:
        special.update(playeruse=True, repeatspecial=True)

    for room in layout.rooms:
        sec = room_sectors[room.index]
        for a, b, door in _room_outline(layout, room):
            if door is None:
                m.line(a, b, m.side(sec, texturemiddle=room.wall_texture))
            else:
                # Door face: front in the room (USE works from the front side only),
                # back in the door sector. One such line per side of the door.
                front = m.side(sec, texturetop=_DOOR_TEXTURE)
                back = m.side(door_sectors[door.index])
                m.line(a, b, front, back, **special)

    for door in layout.doors:
        d = door.rect
        sec = door_sectors[door.index]
        if door.axis == "x":  # side walls along x at y0 and y1
            jambs = [((d.x1, d.y0), (d.x0, d.y0)), ((d.x0, d.y1), (d.x1, d.y1))]
        else:  # side walls along y at x0 and x1
            jambs = [((d.x0, d.y0), (d.x0, d.y1)), ((d.x1, d.y1), (d.x1, d.y0))]
        for a, b in jambs:
            m.line(a, b, m.side(sec, texturemiddle=_DOOR_TRACK), dontpegbottom=True)

    x, y = layout.player_start
    m.things.append(
        {
            "x": float(x),
            "y": float(y),
            "angle": 0,
            "type": 1,  # player 1 start
            "skill1": True,
            "skill2": True,
            "skill3": True,
            "skill4": True,
            "skill5": True,
            "single": True,
        }
    )
    return m.textmap()


def build_decorate() -> str:
    """``DECORATE`` lump defining the goal item :data:`GOAL_CLASS`.

    The Freedoom soulsphere sprite (a bright yellow orb), scaled 1.5x. Picking it up
    counts as an item (``ITEMCOUNT`` goes up by one) and exits the map, which ends the
    ViZDoom episode.

    Examples:
        >>> GOAL_CLASS in build_decorate()
        True
    """
    return f"""ACTOR {GOAL_CLASS} : CustomInventory
{{
  Radius 20
  Height 40
  Scale 1.5
  +COUNTITEM
  +INVENTORY.ALWAYSPICKUP
  Inventory.PickupMessage ""
  Inventory.PickupSound ""
  States
  {{
  Spawn:
    SOUL ABCDCB 6 Bright
    Loop
  Pickup:
    TNT1 A 0 Exit_Normal(0)
    Stop
  }}
}}
"""


def build_wad_bytes(lumps: list[tuple[str, bytes]]) -> bytes:
    """A PWAD holding ``lumps`` (name, data) in order.

    Examples:
        >>> wad = build_wad_bytes([("MAP01", b""), ("TEXTMAP", b"abc")])
        >>> wad[:4], int.from_bytes(wad[4:8], "little"), len(wad)  # magic, lumps, 12+3+2*16
        (b'PWAD', 2, 47)
    """
    header_size = 12
    data = bytearray()
    directory = bytearray()
    for name, payload in lumps:
        if len(name) > 8 or not name.isascii():
            raise ValueError(f"lump name must be <= 8 ASCII characters; got {name!r}")
        directory += struct.pack("<ii8s", header_size + len(data), len(payload), name.encode())
        data += payload
    header = struct.pack("<4sii", b"PWAD", len(lumps), header_size + len(data))
    return bytes(header + data + directory)


def default_cache_dir() -> Path:
    """``$TORCHRL_SOSF_DOOM_CACHE``, else ``$XDG_CACHE_HOME/torchrl_sosf/doom``
    (``~/.cache/torchrl_sosf/doom``).

    Examples:
        >>> import os
        >>> os.environ[CACHE_ENV_VAR] = "/tmp/sosf-doom"
        >>> default_cache_dir()
        PosixPath('/tmp/sosf-doom')
        >>> del os.environ[CACHE_ENV_VAR]
    """
    env = os.environ.get(CACHE_ENV_VAR)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "torchrl_sosf" / "doom"


def generate_four_rooms_wad(
    cache_dir: str | os.PathLike | None = None,
    layout: FourRoomsLayout | None = None,
    map_name: str = "MAP01",
) -> Path:
    """Write the four-room WAD (if not cached yet) and return its path.

    The file is ``<cache_dir>/four_rooms_<hash>.wad`` where ``hash`` is derived from
    the content, so two layouts never share a file and a cached file is reused.
    It is written to a temporary file and renamed, so concurrent processes are safe.

    Args:
        cache_dir: directory of the file; defaults to :func:`default_cache_dir`.
        layout: the map layout; defaults to :func:`four_rooms_layout()`.
        map_name: map marker lump, ``MAPxx``.

    Examples:
        >>> import tempfile
        >>> folder = tempfile.mkdtemp()
        >>> path = generate_four_rooms_wad(folder)
        >>> path.name.startswith("four_rooms_"), path.read_bytes()[:4]
        (True, b'PWAD')
        >>> generate_four_rooms_wad(folder) == path  # cached: same content, same file
        True
    """
    layout = four_rooms_layout() if layout is None else layout
    if not (len(map_name) == 5 and map_name.startswith("MAP") and map_name[3:].isdigit()):
        raise ValueError(f"map_name must look like 'MAP01'; got {map_name!r}")
    wad = build_wad_bytes(
        [
            ("DECORATE", build_decorate().encode()),
            (map_name, b""),
            ("TEXTMAP", build_textmap(layout).encode()),
            ("ENDMAP", b""),
        ]
    )
    digest = hashlib.sha256(wad).hexdigest()[:16]
    directory = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"four_rooms_{digest}.wad"
    if path.exists() and path.read_bytes() == wad:
        return path
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".four_rooms_", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(wad)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


@dataclass(frozen=True)
class BuiltinScenario:
    """A scenario generated at run time: its layout builder, the builder's defaults, its WAD.

    ``DoomEnv(name)`` for a ``name`` of :data:`SCENARIOS` builds the layout
    (:meth:`layout`, or takes its ``layout`` argument), draws the spawns in the layout's
    ``spawn_regions`` (agent and goal, random by default) and plays the WAD :meth:`wad`
    writes. The config checks (``experiments.config.validate``) and the training builder
    (``experiments.builders.make_env``) read the same entry, so a new built-in scenario
    is one entry of :data:`SCENARIOS`.

    Args:
        make_layout: keyword options -> the map's :class:`FourRoomsLayout` (its rooms,
            doors and spawn regions). Default :func:`four_rooms_layout`.
        defaults: the options ``make_layout`` gets unless a caller overrides them.
            Default none.
        options: the config fields (``env.<field>``) the training builder passes on to
            ``make_layout``, e.g. ``("door_mode",)``; the config refuses a non-default
            value of such a field for a scenario that does not list it. Default none.
        write_wad: ``(cache_dir=, layout=, map_name=) -> Path`` of the WAD file.
            Default :func:`generate_four_rooms_wad`.

    Examples:
        >>> small = BuiltinScenario(defaults={"room_size": 256, "door_width": 96})
        >>> small.layout().bounds  # 2 x 2 rooms of 256 with 32-unit walls
        Rect(x0=0, y0=0, x1=544, y1=544)
        >>> small.layout(door_mode="open").door_mode  # a caller's option over the defaults
        'open'
        >>> SCENARIOS["four_rooms"].layout() == four_rooms_layout()
        True
    """

    make_layout: Callable[..., FourRoomsLayout] = four_rooms_layout
    defaults: Mapping[str, Any] = field(default_factory=dict)
    options: tuple[str, ...] = ()
    write_wad: Callable[..., Path] = generate_four_rooms_wad

    def layout(self, **options: Any) -> FourRoomsLayout:
        """The layout: ``make_layout(**defaults, **options)``."""
        return self.make_layout(**{**self.defaults, **options})

    def wad(
        self,
        layout: FourRoomsLayout,
        map_name: str = "MAP01",
        cache_dir: str | os.PathLike | None = None,
    ) -> Path:
        """The WAD of ``layout`` (written, or found in the cache)."""
        return self.write_wad(cache_dir=cache_dir, layout=layout, map_name=map_name)


SCENARIOS: dict[str, BuiltinScenario] = {
    # the paper's map (App. C.3); env.door_mode picks its doors
    "four_rooms": BuiltinScenario(four_rooms_layout, options=("door_mode",)),
}
"""The built-in scenarios by name (any path to a ``.wad`` file is accepted too): adding
one is one entry here (and its test)."""
