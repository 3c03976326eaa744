"""The S3DIS semantic classes and room types, with the ids used everywhere in indoornav."""

from __future__ import annotations

# Order as in the S3DIS / 2D-3D-S papers; the id of a class is its index.
CLASSES: tuple[str, ...] = (
    "ceiling",
    "floor",
    "wall",
    "beam",
    "column",
    "window",
    "door",
    "table",
    "chair",
    "sofa",
    "bookcase",
    "board",
    "clutter",
)
CLASS_ID: dict[str, int] = {c: i for i, c in enumerate(CLASSES)}
# Names found in the real data that map onto a class above.
CLASS_ALIASES: dict[str, str] = {"stairs": "clutter"}

ROOM_TYPES: tuple[str, ...] = (
    "office",
    "conferenceRoom",
    "hallway",
    "WC",
    "pantry",
    "storage",
    "lobby",
    "openspace",
    "auditorium",
    "copyRoom",
    "lounge",
)

# Classes that never make a floor-plan cell busy (paper section 5.1: ceiling, floor, beam).
DEFAULT_IGNORED_CLASSES: tuple[str, ...] = ("ceiling", "floor", "beam")

# A fixed colour per class (RGB) for semantic previews.
CLASS_COLORS: tuple[tuple[int, int, int], ...] = (
    (200, 200, 200),  # ceiling
    (120, 90, 60),  # floor
    (230, 220, 190),  # wall
    (255, 200, 0),  # beam
    (180, 60, 60),  # column
    (90, 170, 230),  # window
    (150, 80, 30),  # door
    (30, 160, 80),  # table
    (230, 90, 150),  # chair
    (140, 60, 200),  # sofa
    (60, 60, 160),  # bookcase
    (40, 200, 200),  # board
    (110, 110, 110),  # clutter
)


def class_id(name: str) -> int | None:
    """Id of a class name (aliases resolved), or None when unknown."""
    name = CLASS_ALIASES.get(name, name)
    return CLASS_ID.get(name)


def split_room_name(room: str) -> tuple[str, int]:
    """``'conferenceRoom_2'`` -> ``('conferenceRoom', 2)``."""
    head, _, num = room.rpartition("_")
    if not head or not num.isdigit():
        raise ValueError(f"room name {room!r} is not '<roomType>_<number>'")
    return head, int(num)


def room_type(room: str) -> str:
    """``'conferenceRoom_2'`` -> ``'conferenceRoom'``; a name not of that form is its own type."""
    try:
        return split_room_name(room)[0]
    except ValueError:
        return room


def room_ids(names) -> dict[str, int]:
    """The id of each room of an area: 1..n in (roomType, number) order; 0 means 'no room'.

    Every loader (points, meshes) uses this rule, so ids agree between sources of one area.
    """
    return {n: i + 1 for i, n in enumerate(sorted(set(names), key=split_room_name))}
