"""Small floors for the planner tests, as layout objects: ``.`` free, ``S`` the start,
anything else blocked (written in the layout format and parsed by
mrobot_common.layout)."""
from mrobot_common import layout as L
from host.rmmt.grid import from_layout


def picture_layout(text: str, heading_deg: int = 0) -> L.Layout:
    rows = [ln for ln in text.strip("\n").splitlines()]
    width = max(len(r) for r in rows)
    grid = ["".join("@" if ch == "S" else "." if ch == "." else "#" for ch in r.ljust(width, "#"))
            for r in rows]
    return L.parse(f'name = "picture"\n[start]\nheading_deg = {heading_deg}\n---\n' + "\n".join(grid),
                   "<picture>")


def picture(text: str, heading_deg: int = 0):
    """The planner's grid of a picture."""
    return from_layout(picture_layout(text, heading_deg))
