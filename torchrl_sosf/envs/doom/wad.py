"""Reading WAD files before ViZDoom sees them: header, lump directory, maps, actor classes.

ViZDoom (ZDoom) handles a bad WAD in the worst ways: a text file named ``x.wad``
silently plays the IWAD's own ``MAP01``, a missing map hangs ``new_episode()``, a
broken IWAD segfaults the Python process. :func:`read_wad` checks a file the way the
engine will read it (a 12-byte ``IWAD``/``PWAD`` header, a lump directory inside the
file, every lump inside the file) and raises a ``ValueError`` naming the file and
what is wrong. :class:`WadInfo` then answers what :class:`~torchrl_sosf.envs.doom.DoomEnv`
needs to know about a map: is it there, can it be exited, which actor classes and
pickups it has; :func:`strip_pickups` writes a copy of a map without its pickups.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import struct
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["WadInfo", "read_wad", "engine_classes", "pickup_types", "strip_pickups"]

# lumps that follow a map marker in the binary (Doom / Hexen) format, in order
_MAP_LUMPS = (
    "THINGS",
    "LINEDEFS",
    "SIDEDEFS",
    "VERTEXES",
    "SEGS",
    "SSECTORS",
    "NODES",
    "SECTORS",
    "REJECT",
    "BLOCKMAP",
    "BEHAVIOR",
    "SCRIPTS",
)
# Linedef specials that end the map. Doom format: S1/W1/G1 (secret) exits.
_DOOM_EXITS = frozenset({11, 51, 52, 124, 197, 198})
# Hexen format / UDMF: Teleport_NewMap, Teleport_EndGame, Exit_Normal, Exit_Secret.
_HEXEN_EXITS = frozenset({74, 75, 243, 244})
_EXIT_WORDS = re.compile(r"\b(Exit_Normal|Exit_Secret|Teleport_NewMap|Teleport_EndGame)\b", re.I)
_DECORATE_ACTOR = re.compile(
    r"^\s*actor\s+([A-Za-z0-9_]+)\s*(?::\s*([A-Za-z0-9_]+))?(?:\s+replaces\s+[A-Za-z0-9_]+)?"
    r"(?:\s+(\d+))?",
    re.I | re.M,
)
_ZSCRIPT_CLASS = re.compile(r"^\s*class\s+([A-Za-z0-9_]+)\s*(?::\s*([A-Za-z0-9_]+))?", re.I | re.M)
_EDNUM = re.compile(r"^\s*(\d+)\s*=\s*\"?([A-Za-z0-9_$]+)", re.M)


def _bad(path, what: str) -> ValueError:
    return ValueError(f"{path}: {what}")


@dataclass(frozen=True)
class WadInfo:
    """The lump directory of one WAD file, checked by :func:`read_wad`.

    ``kind`` is ``"IWAD"`` or ``"PWAD"``; ``lumps`` is the directory as
    ``(name, offset, size)`` in file order; ``maps`` the map marker names in order.

    Examples:
        >>> import tempfile
        >>> from torchrl_sosf.envs.doom import generate_four_rooms_wad
        >>> info = read_wad(generate_four_rooms_wad(tempfile.mkdtemp()))
        >>> info.kind, info.maps, info.map_format("MAP01")
        ('PWAD', ('MAP01',), 'udmf')
        >>> info.can_exit("MAP01"), "sosfgoal" in info.classes()  # the goal item's pickup exits
        (True, True)
    """

    path: str
    kind: str
    lumps: tuple[tuple[str, int, int], ...]
    maps: tuple[str, ...]

    def data(self, index: int) -> bytes:
        """The bytes of lump number ``index``."""
        _, offset, size = self.lumps[index]
        with open(self.path, "rb") as f:
            f.seek(offset)
            return f.read(size)

    def _lump_text(self, name: str) -> list[str]:
        return [
            self.data(i).decode("latin-1") for i, (n, _, _) in enumerate(self.lumps) if n == name
        ]

    def map_lumps(self, map_name: str) -> dict[str, int]:
        """``{lump name: index}`` of the lumps of ``map_name`` (ValueError if absent)."""
        self.require_map(map_name)
        names = [n for n, _, _ in self.lumps]
        start = len(names) - 1 - names[::-1].index(map_name.upper())  # the last one wins
        udmf = names[start + 1] == "TEXTMAP"
        out: dict[str, int] = {}
        for i in range(start + 1, len(names)):
            name = names[i]
            if udmf:  # everything up to ENDMAP belongs to the map
                if name == "ENDMAP":
                    break
                out.setdefault(name, i)
            elif name in _MAP_LUMPS and name not in out:
                out[name] = i
            else:
                break
        return out

    def require_map(self, map_name: str) -> None:
        """Raises a ``ValueError`` listing :attr:`maps` unless ``map_name`` is one of them."""
        if map_name.upper() not in self.maps:
            have = ", ".join(self.maps) if self.maps else "none"
            raise _bad(
                self.path,
                f"map_name {map_name!r} is not in this WAD; its maps: {have}",
            )

    def map_format(self, map_name: str) -> str:
        """``"udmf"``, ``"hexen"`` (binary with ``BEHAVIOR``) or ``"doom"``."""
        lumps = self.map_lumps(map_name)
        if "TEXTMAP" in lumps:
            return "udmf"
        return "hexen" if "BEHAVIOR" in lumps else "doom"

    def linedef_specials(self, map_name: str) -> set[int]:
        """The line specials used by ``map_name``'s linedefs."""
        lumps = self.map_lumps(map_name)
        fmt = self.map_format(map_name)
        if fmt == "udmf":
            text = self.data(lumps["TEXTMAP"]).decode("latin-1")
            blocks = re.findall(r"\blinedef\b[^{]*\{([^}]*)\}", text, flags=re.I)
            found = (re.search(r"\bspecial\s*=\s*(\d+)\s*;", b, flags=re.I) for b in blocks)
            return {int(m.group(1)) for m in found if m}
        data = self.data(lumps["LINEDEFS"]) if "LINEDEFS" in lumps else b""
        if fmt == "hexen":  # v1 v2 flags (3 x int16), special (uint8), args[5], sides
            return {data[k + 6] for k in range(0, len(data) - 15, 16)}
        return {struct.unpack_from("<H", data, k + 6)[0] for k in range(0, len(data) - 13, 14)}

    def can_exit(self, map_name: str) -> bool:
        """Whether something in ``map_name`` may end the map (a heuristic, no false 'no').

        True if a linedef has an exit special, the map's ACS (``BEHAVIOR``) holds an
        ``Exit_Normal`` / ``Exit_Secret`` byte code, or a ``DECORATE`` / ``ZSCRIPT``
        lump of the WAD calls an exit function (as the four-room goal item does).
        """
        fmt = self.map_format(map_name)
        specials = self.linedef_specials(map_name)
        if specials & (_DOOM_EXITS if fmt == "doom" else _HEXEN_EXITS):
            return True
        behavior = self.map_lumps(map_name).get("BEHAVIOR")
        if behavior is not None and any(b in (243, 244) for b in self.data(behavior)):
            return True
        return any(
            _EXIT_WORDS.search(text)
            for name in ("DECORATE", "ZSCRIPT", "SCRIPTS")
            for text in self._lump_text(name)
        )

    def classes(self) -> dict[str, str | None]:
        """``{class name: parent}`` (lower-case) defined by the WAD's ``DECORATE`` / ``ZSCRIPT`` lumps."""
        return _parse_classes(
            self._lump_text("DECORATE") + self._lump_text("ZSCRIPT"), zscript_too=True
        )[0]

    def ednums(self) -> dict[int, str]:
        """``{doomednum: class}`` given by the WAD's ``DECORATE`` lumps."""
        return _parse_classes(self._lump_text("DECORATE"))[1]

    def thing_types(self, map_name: str) -> list[int]:
        """The ``type`` (doomednum) of every thing of ``map_name``, in map order."""
        lumps = self.map_lumps(map_name)
        fmt = self.map_format(map_name)
        if fmt == "udmf":
            text = self.data(lumps["TEXTMAP"]).decode("latin-1")
            return [int(t) for t, _ in _udmf_things(text)]
        data = self.data(lumps["THINGS"]) if "THINGS" in lumps else b""
        size, at = (20, 10) if fmt == "hexen" else (10, 6)
        return [
            struct.unpack_from("<H", data, k + at)[0] for k in range(0, len(data) - size + 1, size)
        ]


def _udmf_things(text: str):
    """``(type, span)`` of each ``thing { ... }`` block of a TEXTMAP."""
    for m in re.finditer(r"\bthing\b[^{;]*\{([^}]*)\}", text, flags=re.I):
        t = re.search(r"\btype\s*=\s*(\d+)\s*;", m.group(1), flags=re.I)
        if t:
            yield t.group(1), m.span()


def read_wad(path: str | os.PathLike, *, role: str = "scenario") -> WadInfo:
    """Reads and checks the header and lump directory of ``path``.

    Raises a ``ValueError`` starting with the file name when the file is missing,
    not a WAD (no ``IWAD``/``PWAD`` magic), truncated, or has a lump directory or a
    lump outside the file. ``role`` names the argument in the message (``"scenario"``,
    ``"iwad"``).

    Examples:
        >>> import os, tempfile
        >>> bad = os.path.join(tempfile.mkdtemp(), "x.wad")
        >>> _ = open(bad, "w").write("this is not a map")
        >>> read_wad(bad)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: .../x.wad: scenario is not a WAD file (header b'this' is not IWAD or PWAD)
    """
    path = str(Path(path).expanduser())
    if not os.path.isfile(path):
        raise _bad(path, f"{role} must be an existing .wad file (no such file)")
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        header = f.read(12)
        if len(header) < 12:
            raise _bad(path, f"{role} is not a WAD file ({size} bytes, a WAD header is 12)")
        magic, count, table = struct.unpack("<4sii", header)
        if magic not in (b"IWAD", b"PWAD"):
            raise _bad(path, f"{role} is not a WAD file (header {magic!r} is not IWAD or PWAD)")
        if count < 0 or table < 12 or table + 16 * count > size:
            raise _bad(
                path,
                f"{role}: broken lump directory ({count} lumps at offset {table}, "
                f"the file has {size} bytes)",
            )
        f.seek(table)
        raw = f.read(16 * count)
    lumps = []
    for k in range(count):
        offset, length, name = struct.unpack_from("<ii8s", raw, 16 * k)
        name = name.split(b"\0", 1)[0].decode("latin-1").upper()
        if length < 0 or offset < 0 or (length and offset + length > size):
            raise _bad(path, f"{role}: lump {k} ({name!r}) lies outside the file")
        lumps.append((name, offset, length))
    names = [n for n, _, _ in lumps]
    maps = tuple(
        n
        for k, n in enumerate(names[:-1])
        if names[k + 1] in ("THINGS", "TEXTMAP") and n not in _MAP_LUMPS
    )
    return WadInfo(path=path, kind=magic.decode(), lumps=tuple(lumps), maps=maps)


def _parse_classes(texts, zscript_too: bool = False):
    parents: dict[str, str | None] = {}
    ednums: dict[int, str] = {}
    for text in texts:
        text = re.sub(r"//[^\n]*", "", text)
        for m in _DECORATE_ACTOR.finditer(text):
            parents.setdefault(m.group(1).lower(), (m.group(2) or "").lower() or None)
            if m.group(3):
                ednums[int(m.group(3))] = m.group(1).lower()
        if zscript_too:
            for m in _ZSCRIPT_CLASS.finditer(text):
                parents.setdefault(m.group(1).lower(), (m.group(2) or "").lower() or None)
    return parents, ednums


@functools.lru_cache(maxsize=4)
def engine_classes(pk3: str) -> tuple[dict[str, str | None], dict[int, str]]:
    """``({class: parent}, {doomednum: class})`` of the engine's ``vizdoom.pk3`` (Doom games).

    Class names are lower-case (ZDoom's class names are case-insensitive).

    Examples:
        >>> import os, vizdoom
        >>> parents, ednums = engine_classes(os.path.join(os.path.dirname(vizdoom.__file__), "vizdoom.pk3"))
        >>> parents["clip"], ednums[2007], parents["medikit"]
        ('ammo', 'clip', 'health')
    """
    with zipfile.ZipFile(pk3) as z:
        texts = [
            z.read(n).decode("latin-1")
            for n in z.namelist()
            if n.startswith("actors/") and n.endswith(".txt")
        ]
        parents, _ = _parse_classes(texts)
        ednums: dict[int, str] = {}
        for name in ("mapinfo/common.txt", "mapinfo/doomcommon.txt", "mapinfo/doomitems.txt"):
            if name in z.namelist():
                text = z.read(name).decode("latin-1")
                block = re.search(r"DoomEdNums\s*\{(.*?)\}", text, flags=re.S)
                for num, cls in _EDNUM.findall(block.group(1) if block else ""):
                    if not cls.startswith("$"):
                        ednums[int(num)] = cls.lower()
    return parents, ednums


def _is_inventory(cls: str, parents: dict[str, str | None]) -> bool:
    seen = set()
    while cls and cls not in seen:
        if cls == "inventory":
            return True
        seen.add(cls)
        cls = parents.get(cls)
    return False


def pickup_types(info: WadInfo, map_name: str, pk3: str) -> set[int]:
    """Doomednums of the pickups (``Inventory`` subclasses) among ``map_name``'s things.

    Examples:
        >>> import os, vizdoom
        >>> pk3 = os.path.join(os.path.dirname(vizdoom.__file__), "vizdoom.pk3")
        >>> info = read_wad(vizdoom.scenarios_path + "/my_way_home.wad")
        >>> sorted(pickup_types(info, "MAP01", pk3))  # the green armour
        [2018]
    """
    parents, ednums = engine_classes(pk3)
    parents = {**parents, **info.classes()}
    ednums = {**ednums, **info.ednums()}
    return {
        t
        for t in set(info.thing_types(map_name))
        if t in ednums and _is_inventory(ednums[t], parents)
    }


def strip_pickups(info: WadInfo, map_name: str, pk3: str, cache_dir: str | os.PathLike) -> Path:
    """A copy of the WAD without the pickups of ``map_name`` (cached by content hash).

    Every thing whose class derives from ``Inventory`` (ammo, health, armour, keys,
    weapons, power-ups) is removed from ``THINGS`` / ``TEXTMAP``; nothing else changes.

    Examples:
        >>> import os, tempfile, vizdoom
        >>> pk3 = os.path.join(os.path.dirname(vizdoom.__file__), "vizdoom.pk3")
        >>> info = read_wad(vizdoom.scenarios_path + "/my_way_home.wad")
        >>> out = read_wad(strip_pickups(info, "MAP01", pk3, tempfile.mkdtemp()))
        >>> sorted(pickup_types(out, "MAP01", pk3)), out.maps
        ([], ('MAP01',))
    """
    drop = pickup_types(info, map_name, pk3)
    lumps = info.map_lumps(map_name)
    fmt = info.map_format(map_name)
    target = lumps["TEXTMAP" if fmt == "udmf" else "THINGS"]
    data = info.data(target)
    if fmt == "udmf":
        text = data.decode("latin-1")
        spans = [span for t, span in _udmf_things(text) if int(t) in drop]
        for a, b in reversed(spans):
            text = text[:a] + text[b:]
        new = text.encode("latin-1")
    else:
        size, at = (20, 10) if fmt == "hexen" else (10, 6)
        records = [data[k : k + size] for k in range(0, len(data) - size + 1, size)]
        new = b"".join(r for r in records if struct.unpack_from("<H", r, at)[0] not in drop)
    from torchrl_sosf.envs.doom.scenario import build_wad_bytes

    out = build_wad_bytes(
        [(name, new if k == target else info.data(k)) for k, (name, _, _) in enumerate(info.lumps)]
    )
    directory = Path(cache_dir).expanduser()
    directory.mkdir(parents=True, exist_ok=True)
    stem = Path(info.path).stem
    path = directory / f"{stem}_nopickups_{hashlib.sha256(out).hexdigest()[:16]}.wad"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".strip_", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(out)
        os.replace(tmp, path)
    return path
