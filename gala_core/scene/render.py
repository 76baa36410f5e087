"""Pictures of Step 1's labelled hypergraph, one per sample (the paper's Figure 1, middle panel).

A figure shows the sample's objects where clustering saw them (``objects.x``, ``objects.y``:
box centres for a detector, the scene-graph layout otherwise), coloured by the hyperedge
(DBSCAN cluster) that holds them, each non-singleton hyperedge outlined by an ellipse around its
members and named by its area label z_i when ``areas.parquet`` gives one (``e<k>`` otherwise).
Objects with an attribute whose counterfactual score r_j >= ``cf_threshold``
(``attribute_scores.parquet``, the flags G_k carries as ``counterfactual="true"``) are ringed in
red. When the sample has a frame, it is drawn on the left, with the detector's boxes in their
hyperedge's colour when the objects have boxes.

Readability rules: no two texts overlap. Object and area names are placed next to their point
by :func:`place_labels`, which measures every candidate position with matplotlib's renderer and
keeps the first that overlaps no text, marker or axes edge; a name that finds no free place is
left off the drawing. Every object, its area, states and flags is also listed beside the drawing
(one line each, measured so lines never collide), so nothing is lost. The axes are fitted to
the drawing (points and ellipses), so the hypergraph fills its panel. The header says what the
counterfactual twist is (``SampleView.twist``, from the generator's manifest for generated
households) and which objects G_k flags.

Figures are drawn with matplotlib's object API (no pyplot state) and saved without the
``Software`` PNG text chunk, so the same inputs give the same bytes with one matplotlib version.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

RELATION_WORDS = ("ontop", "inside", "onfloor", "under", "nextto", "touching", "inroom")
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
           "#bcbd22", "#7f7f7f", "#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5", "#c49c94")
NOISE_COLOUR = "#b0b0b0"
FLAG_COLOUR = "#d62728"


@dataclass
class SampleView:
    """Everything one picture needs, gathered from the artifacts."""

    sample_id: str
    variant: str
    split: str
    task: str
    objects: list[dict]
    hyperedges: list[dict]
    area_of: dict[str, str] = field(default_factory=dict)  # hyperedge_id -> area label
    flags: dict[str, list[tuple[str, float]]] = field(default_factory=dict)  # object -> [(attr, r)]
    frame: Path | None = None
    twist: str = ""  # what the counterfactual changes, in words ("" when not known)
    top_score: tuple[str, str, float] | None = None  # (object label, attribute, r): highest r


def states_of(obj: dict) -> list[str]:
    """The object's unary states from ``objects.attributes`` (relations left out)."""
    return [a for a in obj["attributes"] if a.split(" ")[0] not in RELATION_WORDS
            and not (a.startswith("not ") and a.split(" ")[1] in RELATION_WORDS)]


def _overlaps(a, b) -> bool:
    """Whether two display-space boxes (x0, y0, x1, y1) share area (touching is fine)."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _box(artist, renderer) -> tuple[float, float, float, float]:
    bb = artist.get_window_extent(renderer)
    return (bb.x0, bb.y0, bb.x1, bb.y1)


#: candidate label offsets in points (right, above, left, below, diagonals), tried in order
#: at growing distances
_OFFSETS = [(1, 0.2), (0, 1), (-1, 0.2), (0, -1.3), (1, 1), (-1, 1), (1, -1.3), (-1, -1.3)]


def place_labels(ax, renderer, items: list[tuple[float, float, str, dict]],
                 obstacles: list[tuple[float, float, float, float]],
                 radii: Sequence[float] = (5, 11, 18, 26, 36)) -> list:
    """Place each ``(x, y, text, text_kwargs)`` next to its data point without overlap.

    Args:
        ax: the axes to draw in.
        renderer: the figure canvas renderer (``fig.canvas.get_renderer()``).
        items: labels in priority order (earlier ones get the better places).
        obstacles: display-space boxes labels must avoid (markers, already placed text);
            extended in place with every placed label's box.
        radii: distances (points) from the point tried for each offset direction.

    Returns:
        One ``Text`` (or ``None`` when no free place was found) per item.
    """
    frame = _box(ax, renderer)
    placed = []
    for x, y, text, kw in items:
        chosen = None
        for r in radii:
            for ux, uy in _OFFSETS:
                ha = "left" if ux > 0 else "right" if ux < 0 else "center"
                va = "bottom" if uy > 0.5 else "top" if uy < -0.5 else "center"
                t = ax.annotate(text, (x, y), xytext=(ux * r, uy * r), textcoords="offset points",
                                ha=ha, va=va, zorder=5, annotation_clip=False, **kw)
                box = _box(t, renderer)
                inside = (box[0] >= frame[0] and box[2] <= frame[2] and box[1] >= frame[1]
                          and box[3] <= frame[3])
                if inside and not any(_overlaps(box, o) for o in obstacles):
                    chosen = t
                    obstacles.append(box)
                    break
                t.remove()
            if chosen is not None:
                break
        placed.append(chosen)
    return placed


def _listing_lines(view: "SampleView", edge_of: dict, area_name: dict) -> list[tuple[str, str]]:
    """(text, colour) lines of the side list: each area, then its objects and their states."""
    lines: list[tuple[str, str]] = []
    by_area: dict[str, list[dict]] = {}  # one block per area label (singletons join theirs)
    first_edge: dict[str, str] = {}
    noise = {e["hyperedge_id"] for e in view.hyperedges if e["is_noise"]}
    for o in view.objects:
        edge_id = edge_of.get(o["object_id"], "")
        name = area_name.get(edge_id, "(no hyperedge)")
        by_area.setdefault(name, []).append(o)
        if name not in first_edge or (first_edge[name] in noise and edge_id not in noise):
            first_edge[name] = edge_id
    for name, objs in by_area.items():
        lines.append((name, "area:" + first_edge[name]))
        for o in objs:
            flagged = view.flags.get(o["object_id"], [])
            states = [a for a in states_of(o) if a not in {f for f, _ in flagged}]
            relations = [a for a in o["attributes"] if a.split(" ")[0] in RELATION_WORDS
                         and a.split(" ")[0] != "inroom"]
            parts = [o["label"]] + [_short(a) for a in relations[:1]] + states[:2]
            text = "  " + ", ".join(parts)
            if flagged:
                text += "  [G_k flag: " + ", ".join(f"{a} r={r:.2f}" for a, r in flagged) + "]"
            lines.append((text, FLAG_COLOUR if flagged else "#222222"))
    return lines


def _short(attr: str) -> str:
    """``ontop countertop.n.01_1`` -> ``on countertop_1``."""
    words = attr.split()
    rel = {"ontop": "on", "onfloor": "on floor", "nextto": "next to"}.get(words[0], words[0])
    rest = [w.split(".n.")[0] + "_" + w.rsplit("_", 1)[1] if ".n." in w else w for w in words[1:]]
    return " ".join([rel] + [r for r in rest if not (rel == "on floor" and r.startswith("floor"))])


def draw_sample(view: SampleView, path: Path | None, dpi: int = 90):
    """Draw one sample's picture to ``path`` (PNG); returns the figure (for tests)."""
    from matplotlib.figure import Figure

    frame = _load_frame(view.frame)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(16 if frame is not None else 12.5, 6.4), dpi=dpi)
    FigureCanvasAgg(fig)  # a renderer to measure texts with (no pyplot state)
    renderer = fig.canvas.get_renderer()
    top = _draw_header(fig, renderer, view, dpi)
    ratios = [1.0, 1.9, 1.35] if frame is not None else [1.9, 1.35]
    grid = fig.add_gridspec(1, len(ratios), width_ratios=ratios, left=0.01, right=0.99,
                            bottom=0.02, top=top, wspace=0.04)
    axes = [fig.add_subplot(grid[0, i]) for i in range(len(ratios))]
    ax, side = axes[-2], axes[-1]
    colour_of = _hyperedge_colours(view.hyperedges)
    edge_of = {m: e["hyperedge_id"] for e in view.hyperedges for m in e["member_ids"]}
    pos = {o["object_id"]: (o["x"], o["y"]) for o in view.objects}
    area_name = {e["hyperedge_id"]: view.area_of.get(e["hyperedge_id"])
                 or e["hyperedge_id"].rsplit("#", 1)[-1] for e in view.hyperedges}

    if frame is not None:
        _draw_frame_panel(axes[0], frame, view.objects, colour_of, edge_of)
    area_anchor = _draw_hypergraph(ax, view, pos, colour_of, edge_of, area_name)
    n_left_off = _place_names(ax, renderer, view, pos, area_anchor)
    _draw_listing(side, renderer, view, edge_of, area_name, colour_of, n_left_off)
    if path is not None:
        fig.savefig(path, format="png", metadata={"Software": None})
    return fig


def _load_frame(path: Path | None):
    """The frame as an RGB PIL image, or None without one."""
    if path is None:
        return None
    from PIL import Image

    with Image.open(path) as img:
        return img.convert("RGB")


def _draw_header(fig, renderer, view: SampleView, dpi: int) -> float:
    """Write the header lines (sample, task, twist, G_k flags) from the figure's top; return
    the figure fraction the axes may reach up to (room left for their titles)."""
    flagged = [f"{o['label']} ({', '.join(a for a, _ in view.flags[o['object_id']])})"
               for o in view.objects if o["object_id"] in view.flags]
    header = [f"{view.sample_id} ({view.variant}, {view.split})",
              view.task.split("\n")[0][:150]]
    if view.variant == "counterfactual" or view.twist:
        header.append("counterfactual twist: " + (view.twist or "not recorded"))
    top = (f"; highest r: {view.top_score[0]} {view.top_score[1]} ({view.top_score[2]:.2f})"
           if view.top_score and not flagged else "")
    header.append("G_k flags: " + (", ".join(flagged)[:160] if flagged else "none") + top)
    y_px = fig.bbox.height - 6
    for j, line in enumerate(header):
        t = fig.text(0.01, y_px / fig.bbox.height, line, fontsize=10 if j == 0 else 8.5,
                     fontweight="bold" if j == 0 else "normal", va="top",
                     color=FLAG_COLOUR if line.startswith("counterfactual") else "#222222")
        y_px = _box(t, renderer)[1] - 4
    return (y_px - 2.2 * 9 * dpi / 72) / fig.bbox.height  # leave room for the axes titles


def _hyperedge_colours(hyperedges: list[dict]) -> dict[str, str]:
    """hyperedge_id -> its colour: the palette in order, grey for noise (singletons)."""
    colour_of: dict[str, str] = {}
    k = 0
    for edge in hyperedges:
        if edge["is_noise"]:
            colour_of[edge["hyperedge_id"]] = NOISE_COLOUR
        else:
            colour_of[edge["hyperedge_id"]] = PALETTE[k % len(PALETTE)]
            k += 1
    return colour_of


def _draw_frame_panel(ax, frame, objects: list[dict], colour_of: dict[str, str],
                      edge_of: dict[str, str]) -> None:
    """The frame, with each object's box (where it has one) in its hyperedge's colour."""
    from matplotlib.patches import Rectangle

    ax.imshow(frame)
    ax.set_axis_off()
    ax.set_title("frame", fontsize=9)
    for o in objects:
        if o["bbox"] is not None:
            x1, y1, x2, y2 = o["bbox"]
            ax.add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, lw=1.5,
                                   edgecolor=colour_of.get(edge_of.get(o["object_id"]),
                                                           NOISE_COLOUR)))


def _draw_hypergraph(ax, view: SampleView, pos: dict[str, tuple[float, float]],
                     colour_of: dict[str, str], edge_of: dict[str, str],
                     area_name: dict[str, str]) -> list[tuple[float, float, str, str]]:
    """Ellipses around the non-singleton hyperedges, the object markers, axes fitted to both;
    returns the (x, y, area name, colour) anchors of the area names."""
    from matplotlib.patches import Ellipse

    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    span_x, span_y = max(1e-6, max(xs) - min(xs)), max(1e-6, max(ys) - min(ys))
    pad_x, pad_y = 0.035 * span_x + 0.2, 0.06 * span_y + 0.2
    lo_x, hi_x, lo_y, hi_y = min(xs), max(xs), min(ys), max(ys)
    area_anchor = []
    for edge in view.hyperedges:
        members = [pos[m] for m in edge["member_ids"] if m in pos]
        if edge["is_noise"] or len(members) < 2:
            continue
        cx, cy = edge["centroid_x"], edge["centroid_y"]
        colour = colour_of[edge["hyperedge_id"]]
        rx = max(abs(cx - p[0]) for p in members) + pad_x
        ry = max(abs(cy - p[1]) for p in members) + pad_y
        ax.add_patch(Ellipse((cx, cy), 2 * rx, 2 * ry, facecolor=colour, alpha=0.12,
                             edgecolor=colour, lw=1.2))
        lo_x, hi_x = min(lo_x, cx - rx), max(hi_x, cx + rx)
        lo_y, hi_y = min(lo_y, cy - ry), max(hi_y, cy + ry)
        area_anchor.append((cx, cy + ry, area_name[edge["hyperedge_id"]], colour))
    for o in view.objects:
        x, y = o["x"], o["y"]
        colour = colour_of.get(edge_of.get(o["object_id"]), NOISE_COLOUR)
        flagged = view.flags.get(o["object_id"], [])
        ax.scatter([x], [y], s=60 if flagged else 40, color=colour,
                   edgecolors=FLAG_COLOUR if flagged else "black",
                   linewidths=2.4 if flagged else 0.5, zorder=3)
    mx, my = 0.04 * (hi_x - lo_x) + 1e-6, 0.10 * (hi_y - lo_y) + 1e-6
    ax.set_xlim(lo_x - mx, hi_x + mx)
    ax.set_ylim(lo_y - my, hi_y + my)
    ax.set_xticks([])
    ax.set_yticks([])
    n_edges = sum(1 for e in view.hyperedges if not e["is_noise"])
    ax.set_title(f"hypergraph: {len(view.objects)} objects, {n_edges} areas + "
                 f"{len(view.hyperedges) - n_edges} singletons (red ring: G_k flag)",
                 fontsize=9)
    return area_anchor


def _place_names(ax, renderer, view: SampleView, pos: dict[str, tuple[float, float]],
                 area_anchor: list[tuple[float, float, str, str]]) -> int:
    """Place the area names, then the object names (flagged ones first), clear of the markers
    and of each other; return how many found no free place."""
    obstacles = []
    for x, y in pos.values():  # markers: a few points around each
        px, py = ax.transData.transform((x, y))
        obstacles.append((px - 4, py - 4, px + 4, py + 4))
    items = [(x, y, name, {"fontsize": 7.5, "fontweight": "bold", "color": colour})
             for x, y, name, colour in area_anchor]
    flagged_first = sorted(view.objects, key=lambda o: o["object_id"] not in view.flags)
    items += [(o["x"], o["y"], o["label"], {"fontsize": 7,
                                            "color": FLAG_COLOUR if o["object_id"] in view.flags
                                            else "#111111"}) for o in flagged_first]
    placed = place_labels(ax, renderer, items, obstacles)
    return sum(1 for t in placed if t is None)


def _draw_listing(side, renderer, view: SampleView, edge_of: dict[str, str],
                  area_name: dict[str, str], colour_of: dict[str, str], n_left_off: int) -> None:
    """The side list, one measured line under the other (too wide: shortened; out of room:
    "… N more lines")."""
    side.set_axis_off()
    side.set_xlim(0, 1)
    side.set_ylim(0, 1)
    lines = _listing_lines(view, edge_of, area_name)
    if n_left_off:
        lines.insert(0, (f"({n_left_off} names did not fit on the drawing: listed here)",
                         "#666666"))
    frame_box = _box(side, renderer)
    y = frame_box[3]
    shown = 0
    for i, (text, colour) in enumerate(lines):
        is_area = colour.startswith("area:")
        c = colour_of.get(colour[5:], NOISE_COLOUR) if is_area else colour
        t = side.text(0, 0, text, transform=None, fontsize=7.2, color=c,
                      fontweight="bold" if is_area else "normal", va="top", ha="left")
        t.set_position((frame_box[0], y))
        box = _box(t, renderer)
        while box[2] > frame_box[2] and len(t.get_text()) > 8:  # too wide: shorten
            t.set_text(t.get_text()[:-8] + "…")
            box = _box(t, renderer)
        if box[1] < frame_box[1] + 14 and i < len(lines) - 1:
            t.remove()
            more = side.text(0, 0, f"… {len(lines) - shown} more lines", transform=None,
                             fontsize=7, color="#666666", va="top", ha="left")
            more.set_position((frame_box[0], y))
            break
        shown += 1
        y = box[1] - 1.5


def text_boxes(fig) -> list[tuple[str, tuple[float, float, float, float]]]:
    """(text, display box) of every visible, non-empty text of a drawn figure."""
    from matplotlib.text import Text

    renderer = fig.canvas.get_renderer()
    out = []
    for t in fig.findobj(Text):
        if t.get_visible() and t.get_text().strip() and t.figure is not None:
            out.append((t.get_text(), _box(t, renderer)))
    return out


def index_html(entries: Sequence[dict], title: str = "GaLa: Step 1 hypergraphs") -> str:
    """A static page listing every picture with its sample, variant, areas and flags."""
    cards = []
    for e in entries:
        areas = ", ".join(html.escape(a) for a in e["areas"]) or "no area labels"
        flags = ", ".join(html.escape(f) for f in e["flags"]) or "none"
        cards.append(
            f'<figure><a href="{html.escape(e["file"])}"><img src="{html.escape(e["file"])}" '
            f'alt="{html.escape(e["sample_id"])}" loading="lazy"></a><figcaption>'
            f'<b>{html.escape(e["sample_id"])}</b> ({html.escape(e["variant"])}, '
            f'{html.escape(e["split"])})<br>{html.escape(e["task"])}<br>areas: {areas}<br>'
            + (f'counterfactual twist: {html.escape(e["twist"])}<br>' if e.get("twist") else "")
            + f'counterfactual flags: {flags}</figcaption></figure>')
    return ("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>"
            f"{html.escape(title)}</title><style>body{{font-family:sans-serif;margin:1em}}"
            "figure{display:inline-block;width:46%;vertical-align:top;margin:0.5em}"
            "img{width:100%;border:1px solid #ccc}figcaption{font-size:0.8em}</style></head>"
            f"<body><h1>{html.escape(title)}</h1><p>{len(entries)} samples; colours are "
            "hyperedges, labels their areas, red rings counterfactual attributes.</p>\n"
            + "\n".join(cards) + "\n</body></html>\n")
