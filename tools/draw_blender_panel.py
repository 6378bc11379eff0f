"""Draws the cvp-rs sidebar panel from the layout its own draw() produced (recorded headless by
tools/blender_screenshots.py, which cannot show Blender's UI without a window):

    python tools/draw_blender_panel.py docs/images/blender_panel.json docs/images/blender_panel.png

A drawing in Blender's default dark theme, not a screenshot: the boxes, rows, buttons, fields
and the pair list are the ones the panel's draw() asked for, with the scene's values.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import FancyBboxPatch

LINE = 22.0
PAD = 6.0
WIDTH = 330.0
ICONS = {
    "ADD": "+",
    "REMOVE": "−",
    "RESTRICT_SELECT_OFF": "◎",
    "MOD_MIRROR": "⇄",
    "IMPORT": "↓",
    "TRASH": "✕",
    "PLAY": "▶",
    "FILEBROWSER": "",
    "FILE_TICK": "",
}
BG, BOX, BUTTON, FIELD, TEXT, ACTIVE, ADDED = (
    "#303030",
    "#282828",
    "#545454",
    "#1d1d1d",
    "#e6e6e6",
    "#4772b3",
    "#e8902e",
)


def height(n: dict) -> float:
    k, leaf = n["kind"], n["leaf"]
    if k == "list":
        return LINE * max(
            leaf["rows"], len(leaf["items"]) if len(leaf["items"]) < leaf["rows"] else leaf["rows"]
        )
    if k in ("label", "prop", "operator"):
        return LINE
    if k == "sep":
        return PAD
    hs = [height(c) for c in n["children"]]
    if k == "row":
        return max(hs, default=0.0)
    return sum(hs) + (2 * PAD if k == "box" else 0.0) + (PAD * (len(hs) - 1) if k == "box" else 0.0)


def narrow(n: dict) -> bool:
    """Icon-only buttons and columns of them take one button's width in a row."""
    if n["kind"] == "operator":
        return not n["leaf"]["text"]
    if n["kind"] == "column":
        return all(narrow(c) or c["kind"] == "sep" for c in n["children"])
    return False


def draw(ax, n: dict, x: float, y: float, w: float) -> None:
    k, leaf = n["kind"], n["leaf"]
    h = height(n)
    if k == "box":
        ax.add_patch(
            FancyBboxPatch((x, y - h), w, h, boxstyle="round,pad=0,rounding_size=4", fc=BOX, ec="#3d3d3d")
        )
        cy = y - PAD
        for c in n["children"]:
            draw(ax, c, x + PAD, cy, w - 2 * PAD)
            cy -= height(c) + PAD
        return
    if k == "column":
        cy = y
        for c in n["children"]:
            draw(ax, c, x, cy, w)
            cy -= height(c)
        return
    if k == "row":
        kids = n["children"]
        small = [narrow(c) for c in kids]
        unit = LINE + 2
        free = w - unit * sum(small)
        wide = max(1, len(kids) - sum(small))
        cx = x
        for c, s in zip(kids, small):
            cw = unit if s else free / wide
            draw(ax, c, cx, y, cw - 2)
            cx += cw
        return
    mid = y - LINE / 2
    if k == "label":
        ax.text(x + 2, mid, leaf["text"], color=TEXT, va="center", fontsize=8.5)
    elif k == "operator":
        ax.add_patch(
            FancyBboxPatch(
                (x, y - LINE + 2), w, LINE - 4, boxstyle="round,pad=0,rounding_size=3", fc=BUTTON, ec="none"
            )
        )
        icon = ICONS.get(leaf["icon"], "")
        label = f"{icon} {leaf['text']}".strip() if leaf["text"] else icon
        ax.text(x + w / 2, mid, label, color=TEXT, va="center", ha="center", fontsize=8.5)
    elif k == "prop":
        t, v, text = leaf["type"], leaf["value"], leaf["text"]
        if t == "BOOLEAN":
            ax.add_patch(
                FancyBboxPatch(
                    (x + 2, mid - 6),
                    12,
                    12,
                    boxstyle="round,pad=0,rounding_size=2",
                    fc=ACTIVE if v else FIELD,
                    ec="none",
                )
            )
            ax.text(x + 20, mid, text, color=TEXT, va="center", fontsize=8.5)
        else:
            ax.add_patch(
                FancyBboxPatch(
                    (x, y - LINE + 2),
                    w,
                    LINE - 4,
                    boxstyle="round,pad=0,rounding_size=3",
                    fc=FIELD,
                    ec="none",
                )
            )
            value = "" if v in (None, "None") else str(v)
            if len(value) > 34:
                value = "…" + value[-33:]
            shown = f"{text}: {value}" if text else value
            ax.text(x + 6, mid, shown, color=TEXT, va="center", fontsize=8.5)
    elif k == "list":
        ax.add_patch(
            FancyBboxPatch((x, y - h), w, h, boxstyle="round,pad=0,rounding_size=3", fc=FIELD, ec="none")
        )
        for i, it in enumerate(leaf["items"][: leaf["rows"]]):
            ry = y - i * LINE
            if i == leaf["active"]:
                ax.add_patch(
                    FancyBboxPatch(
                        (x + 1, ry - LINE + 1), w - 2, LINE - 2, boxstyle="square,pad=0", fc=ACTIVE, ec="none"
                    )
                )
            ax.text(
                x + 6,
                ry - LINE / 2,
                "●" if it["added"] else "◆",
                color=ADDED if it["added"] else TEXT,
                va="center",
                fontsize=7,
            )
            ax.text(x + 20, ry - LINE / 2, it["text"], color=TEXT, va="center", fontsize=8.5)
            ax.text(x + w - 6, ry - LINE / 2, it["right"], color=TEXT, va="center", ha="right", fontsize=8.5)


def main(src: str, out: str) -> None:
    tree = json.loads(Path(src).read_text())
    h = height(tree) + 2 * PAD + LINE
    fig = Figure(figsize=((WIDTH + 2 * PAD) / 100, h / 100), dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, WIDTH + 2 * PAD)
    ax.set_ylim(0, h)
    ax.axis("off")
    fig.patch.set_facecolor(BG)
    ax.text(PAD + 2, h - LINE / 2 - 2, "▾ cvp-rs", color=TEXT, va="center", fontsize=9.5, weight="bold")
    draw(ax, tree, PAD, h - LINE - PAD, WIDTH)
    fig.savefig(out, facecolor=BG)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
