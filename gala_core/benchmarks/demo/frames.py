"""Top-down sketches of a generated scene, drawn with PIL, as the instance's frames.

ActPlan-1K ships simulator frames beside each instance; the generated households ship a floor
plan instead: rooms side by side, furniture as labelled boxes inside them, small objects as
discs on (or, dashed, in) their furniture or on the floor, coloured by category, with their
states marked (burnt: black core; stained: brown ring; frozen: blue ring; dusty: grey ring;
perished: green ring). Same problem, same bytes: PIL writes no timestamp into the PNG.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from gala_core.data.bddl import NON_OBJECT_CATEGORIES, BddlProblem, category_label
from gala_core.scene.layout import anchors

SIZE = (480, 300)
STATE_RING = {"stained": (120, 72, 30), "frozen": (70, 150, 230), "dusty": (150, 150, 150),
              "perished": (90, 130, 40)}
ROOM_FILL = (246, 243, 236)
FURNITURE_FILL = (214, 200, 176)


def _colour(category: str) -> tuple[int, int, int]:
    d = hashlib.sha256(category.encode()).digest()
    return 60 + d[0] % 170, 60 + d[1] % 170, 60 + d[2] % 170


def draw_frame(problem: BddlProblem, path: str | Path) -> None:
    """Draw the floor plan of ``problem`` to the PNG ``path``."""
    rooms = problem.rooms
    anchor_of = anchors(problem)
    states: dict[str, set[str]] = {}
    for lit in problem.init:
        if lit.positive and len(lit.atom.args) == 1:
            states.setdefault(lit.atom.args[0], set()).add(lit.atom.predicate)
    furniture_by_room: dict[str, list[str]] = {}
    for inst, room in rooms.items():
        if problem.objects.get(inst) not in NON_OBJECT_CATEGORIES:
            furniture_by_room.setdefault(room, []).append(inst)
    floors = {room: inst for inst, room in rooms.items() if problem.objects.get(inst) == "floor.n.01"}
    room_names = sorted(set(rooms.values()))
    img = Image.new("RGB", SIZE, (255, 255, 255))
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    width = SIZE[0] // max(1, len(room_names))
    boxes: dict[str, tuple[int, int, int, int]] = {}
    for r, room in enumerate(room_names):
        x0, x1 = r * width + 4, (r + 1) * width - 4
        d.rectangle((x0, 4, x1, SIZE[1] - 4), fill=ROOM_FILL, outline=(90, 90, 90), width=2)
        d.text((x0 + 4, 8), room.replace("_", " "), fill=(40, 40, 40), font=font)
        pieces = sorted(furniture_by_room.get(room, []))
        for k, inst in enumerate(pieces):
            top = 26 + k * 52
            box = (x0 + 8, top, x1 - 8, top + 42)
            boxes[inst] = box
            ring = next((c for st, c in STATE_RING.items() if st in states.get(inst, ())), None)
            d.rectangle(box, fill=FURNITURE_FILL, outline=ring or (110, 90, 60),
                        width=3 if ring else 1)
            d.text((box[0] + 3, box[1] + 2), category_label(problem.objects[inst])[:14],
                   fill=(50, 40, 30), font=font)
        if room in floors:
            boxes[floors[room]] = (x0 + 8, SIZE[1] - 44, x1 - 8, SIZE[1] - 10)
    slots: dict[str, int] = {}
    for inst, cat in problem.objects.items():
        if cat in NON_OBJECT_CATEGORIES or inst in rooms:
            continue
        support = anchor_of.get(inst)
        while support is not None and support not in boxes:
            support = anchor_of.get(support)
        if support is None:
            continue
        box = boxes[support]
        k = slots.get(support, 0)
        slots[support] = k + 1
        cx = box[0] + 10 + (k * 14) % max(14, box[2] - box[0] - 16)
        cy = box[3] - 9 - 13 * ((k * 14) // max(14, box[2] - box[0] - 16))
        outline = None
        for state, colour in STATE_RING.items():
            if state in states.get(inst, ()):
                outline = colour
        d.ellipse((cx - 5, cy - 5, cx + 5, cy + 5), fill=_colour(cat),
                  outline=outline or (30, 30, 30), width=3 if outline else 1)
        if "burnt" in states.get(inst, ()):
            d.ellipse((cx - 2, cy - 2, cx + 2, cy + 2), fill=(0, 0, 0))
    img.save(path, format="PNG", optimize=False)
