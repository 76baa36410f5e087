"""Pictures of Step 1's labelled hypergraph, one per sample (the paper's Figure 1, middle panel).

A figure shows the sample's objects where clustering saw them (``objects.x``, ``objects.y``:
box centres for a detector, the scene-graph layout otherwise), coloured by the hyperedge
(DBSCAN cluster) that holds them, each non-singleton hyperedge outlined by a circle around its
members and named by its area label z_i when ``areas.parquet`` gives one (``e<k>`` otherwise).
Objects with an attribute whose counterfactual score r_j >= ``cf_threshold``
(``attribute_scores.parquet``) are ringed in red and the attribute is written beside them;
other ``:init`` states are written in grey. When the sample has a frame, it is drawn on the
left, with the detector's boxes in their hyperedge's colour when the objects have boxes.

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


def states_of(obj: dict) -> list[str]:
    """The object's unary states from ``objects.attributes`` (relations left out)."""
    return [a for a in obj["attributes"] if a.split(" ")[0] not in RELATION_WORDS
            and not (a.startswith("not ") and a.split(" ")[1] in RELATION_WORDS)]


def draw_sample(view: SampleView, path: Path, dpi: int = 90) -> None:
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse, Rectangle

    frame = None
    if view.frame is not None:
        from PIL import Image

        with Image.open(view.frame) as img:
            frame = img.convert("RGB")
    fig = Figure(figsize=(13 if frame is not None else 8, 5.2), dpi=dpi, layout="constrained")
    axes = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.6]}) if frame is not None \
        else [fig.subplots(1, 1)]
    ax = axes[-1]
    colour_of: dict[str, str] = {}
    k = 0
    for edge in view.hyperedges:
        if edge["is_noise"]:
            colour_of[edge["hyperedge_id"]] = NOISE_COLOUR
        else:
            colour_of[edge["hyperedge_id"]] = PALETTE[k % len(PALETTE)]
            k += 1
    edge_of = {m: e["hyperedge_id"] for e in view.hyperedges for m in e["member_ids"]}
    pos = {o["object_id"]: (o["x"], o["y"]) for o in view.objects}

    if frame is not None:
        axes[0].imshow(frame)
        axes[0].set_axis_off()
        axes[0].set_title("frame", fontsize=9)
        for o in view.objects:
            if o["bbox"] is not None:
                x1, y1, x2, y2 = o["bbox"]
                axes[0].add_patch(Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, lw=1.5,
                                            edgecolor=colour_of.get(edge_of.get(o["object_id"]),
                                                                    NOISE_COLOUR)))

    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    dx = 0.012 * max(1.0, max(xs) - min(xs))
    dy = 0.03 * max(1.0, max(ys) - min(ys))
    for edge in view.hyperedges:
        members = [pos[m] for m in edge["member_ids"] if m in pos]
        if not members:
            continue
        cx, cy = edge["centroid_x"], edge["centroid_y"]
        colour = colour_of[edge["hyperedge_id"]]
        if not edge["is_noise"] and len(members) > 1:
            rx = max(abs(cx - p[0]) for p in members) + 4 * dx
            ry = max(abs(cy - p[1]) for p in members) + 3 * dy
            ax.add_patch(Ellipse((cx, cy), 2 * rx, 2 * ry, facecolor=colour, alpha=0.12,
                                 edgecolor=colour, lw=1.2))
            name = view.area_of.get(edge["hyperedge_id"]) or edge["hyperedge_id"].rsplit("#", 1)[-1]
            ax.text(cx, cy + ry + dy, name, ha="center", va="bottom", fontsize=8,
                    fontweight="bold", color=colour)
    for o in view.objects:
        x, y = o["x"], o["y"]
        colour = colour_of.get(edge_of.get(o["object_id"]), NOISE_COLOUR)
        flagged = view.flags.get(o["object_id"], [])
        ax.scatter([x], [y], s=46, color=colour, edgecolors=FLAG_COLOUR if flagged else "black",
                   linewidths=2.2 if flagged else 0.5, zorder=3)
        ax.text(x + dx, y + dy, o["label"], fontsize=6.5, rotation=25, zorder=4)
        if flagged:
            text = ", ".join(f"{a} r={r:.2f}" for a, r in flagged)
            ax.text(x + dx, y - 2 * dy, text, fontsize=6, color=FLAG_COLOUR, zorder=4)
        else:
            st = states_of(o)
            if st:
                ax.text(x + dx, y - 2 * dy, ", ".join(st), fontsize=5.5, color="#666666",
                        zorder=4)
    ax.margins(0.08, 0.2)
    ax.set_xticks([])
    ax.set_yticks([])
    n_edges = sum(1 for e in view.hyperedges if not e["is_noise"])
    ax.set_title(f"hypergraph: {len(view.objects)} objects, {n_edges} areas + "
                 f"{len(view.hyperedges) - n_edges} singletons", fontsize=9)
    fig.suptitle(f"{view.sample_id} ({view.variant}, {view.split})", fontsize=10)
    fig.savefig(path, format="png", metadata={"Software": None})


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
            f'counterfactual flags: {flags}</figcaption></figure>')
    return ("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>"
            f"{html.escape(title)}</title><style>body{{font-family:sans-serif;margin:1em}}"
            "figure{display:inline-block;width:46%;vertical-align:top;margin:0.5em}"
            "img{width:100%;border:1px solid #ccc}figcaption{font-size:0.8em}</style></head>"
            f"<body><h1>{html.escape(title)}</h1><p>{len(entries)} samples; colours are "
            "hyperedges, labels their areas, red rings counterfactual attributes.</p>\n"
            + "\n".join(cards) + "\n</body></html>\n")
