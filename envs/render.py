"""Pictures of packings: text (``ansi``) and RGB arrays (2D rectangles, 3D isometric boxes).

Plain numpy, so rendering needs no optional dependency.
"""

from __future__ import annotations

import string

import numpy as np

__all__ = ["item_colour", "render_ansi", "render_rgb"]

_GLYPHS = string.ascii_uppercase + string.ascii_lowercase + string.digits


#: largest text picture, in cells of the bin (all layers together)
MAX_ANSI_CELLS = 200_000
#: longest side of an RGB picture, in pixels (about)
MAX_PIXELS = 2048


def item_colour(i: int) -> np.ndarray:
    """A stable, distinct RGB colour per item index (golden-ratio hue walk)."""
    h = (i * 0.618033988749895) % 1.0
    s, v = 0.55, 0.92
    k = np.array([5.0, 3.0, 1.0])
    c = v - v * s * np.clip(np.minimum((k + h * 6) % 6, 4 - (k + h * 6) % 6), 0, 1)
    return (c * 255).astype(np.uint8)


def render_ansi(pos: np.ndarray, size: np.ndarray, ids: np.ndarray) -> str:
    """Text picture: one glyph per item; 2D is drawn with y up, 3D as one x-y grid per z layer.

    A bin of more than :data:`MAX_ANSI_CELLS` cells is not drawn (only its extents are), since the
    picture grows with the coordinates.
    """
    dim = pos.shape[1] if len(pos) else 2
    if len(pos) == 0:
        return "(empty bin)\n"
    ext = (pos + size).max(axis=0)
    if int(np.prod(ext.astype(np.float64))) > MAX_ANSI_CELLS:
        return f"bin {' x '.join(str(int(e)) for e in ext)} ({len(pos)} items; too large to draw as text)\n"
    glyph = [_GLYPHS[i % len(_GLYPHS)] for i in ids]
    if dim == 2:
        grid = np.full((ext[1], ext[0]), ".", dtype="<U1")
        for g, p, s in zip(glyph, pos, size):
            grid[p[1] : p[1] + s[1], p[0] : p[0] + s[0]] = g
        rows = ["".join(r) for r in grid[::-1]]
        return "\n".join(rows) + f"\nbin {ext[0]} x {ext[1]}\n"
    out = []
    for z in range(ext[2]):
        grid = np.full((ext[1], ext[0]), ".", dtype="<U1")
        for g, p, s in zip(glyph, pos, size):
            if p[2] <= z < p[2] + s[2]:
                grid[p[1] : p[1] + s[1], p[0] : p[0] + s[0]] = g
        out.append(f"z={z}\n" + "\n".join("".join(r) for r in grid[::-1]))
    return "\n".join(out) + f"\nbin {ext[0]} x {ext[1]} x {ext[2]}\n"


def _fill_polygon(img: np.ndarray, poly: np.ndarray, colour: np.ndarray) -> None:
    """Fill a convex polygon (vertices ``(V, 2)`` in pixel ``(x, y)``) in place."""
    x0, y0 = np.floor(poly.min(axis=0)).astype(int)
    x1, y1 = np.ceil(poly.max(axis=0)).astype(int)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, img.shape[1]), min(y1, img.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    px, py = xx + 0.5, yy + 0.5
    inside_pos = np.ones(px.shape, bool)
    inside_neg = np.ones(px.shape, bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        cross = (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
        inside_pos &= cross >= 0
        inside_neg &= cross <= 0
    mask = inside_pos | inside_neg
    img[y0:y1, x0:x1][mask] = colour


def _draw_outline(img: np.ndarray, poly: np.ndarray) -> None:
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        n = int(max(abs(b - a).max(), 1)) * 2
        t = np.linspace(0, 1, n)
        pts = np.round(a[None] + (b - a)[None] * t[:, None]).astype(int)
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < img.shape[1]) & (pts[:, 1] >= 0) & (pts[:, 1] < img.shape[0])
        img[pts[ok, 1], pts[ok, 0]] = 40


def render_rgb(pos: np.ndarray, size: np.ndarray, ids: np.ndarray, *, cell: int = 24) -> np.ndarray:
    """RGB picture, shape ``(H, W, 3)`` uint8: rectangles in 2D, isometric boxes in 3D.

    :param cell: pixels per unit length, reduced (to a fraction, for large coordinates) so that no side
        of the picture exceeds about :data:`MAX_PIXELS`.
    """
    dim = pos.shape[1] if len(pos) else 2
    ext = (pos + size).max(axis=0) if len(pos) else np.ones(dim, int)
    longest = float(ext.max()) * (2.0 if dim == 3 else 1.0)  # the isometric view spans about x + y
    if longest * cell > MAX_PIXELS:
        cell = MAX_PIXELS / longest
        if dim == 2:
            # integer pixel coordinates: scale the packing instead (edges may merge, nothing is allocated)
            lo = np.floor(pos * cell).astype(np.int64)
            hi = np.maximum(lo + 1, np.floor((pos + size) * cell).astype(np.int64))
            pos, size, cell = lo, hi - lo, 1
            ext = (pos + size).max(axis=0)
    if dim == 2:
        w, h = int(ext[0]) * cell + 2, int(ext[1]) * cell + 2
        img = np.full((h, w, 3), 255, np.uint8)
        for i, p, s in zip(ids, pos, size):
            x0, x1 = p[0] * cell + 1, (p[0] + s[0]) * cell + 1
            y0, y1 = h - 1 - (p[1] + s[1]) * cell, h - 1 - p[1] * cell
            img[y0:y1, x0:x1] = item_colour(int(i))
            img[y0:y1, [x0, x1 - 1]] = 40
            img[[y0, y1 - 1], x0:x1] = 40
        return img
    # isometric projection in pixel coordinates (row grows downwards): u = (x - y) cos30, v = (x + y) sin30 - z
    c30, s30 = np.cos(np.pi / 6) * cell, np.sin(np.pi / 6) * cell

    def proj(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float)
        return np.stack([(p[..., 0] - p[..., 1]) * c30, (p[..., 0] + p[..., 1]) * s30 - p[..., 2] * cell], -1)

    corners = np.array([[x, y, z] for x in (0, ext[0]) for y in (0, ext[1]) for z in (0, ext[2])])
    pc = proj(corners)
    off = -pc.min(axis=0) + 4
    w, h = (pc.max(axis=0) - pc.min(axis=0) + 8).astype(int)
    img = np.full((h, w, 3), 255, np.uint8)
    # painter's order: the viewer looks from (+x, +y, +z), so boxes with a small x + y + z are drawn first
    order = sorted(range(len(pos)), key=lambda k: (pos[k, 0] + pos[k, 1] + pos[k, 2], pos[k, 2]))
    for k in order:
        x, y, z = pos[k]
        a, b, c = size[k]
        base = item_colour(int(ids[k])).astype(float)
        faces = [
            ([x, y, z + c], [x + a, y, z + c], [x + a, y + b, z + c], [x, y + b, z + c]),  # top
            ([x + a, y, z], [x + a, y + b, z], [x + a, y + b, z + c], [x + a, y, z + c]),  # +x side
            ([x, y + b, z], [x + a, y + b, z], [x + a, y + b, z + c], [x, y + b, z + c]),  # +y side
        ]
        for face, shade in zip(faces, (1.0, 0.8, 0.62)):
            poly = proj(np.array(face)) + off
            _fill_polygon(img, poly, (base * shade).astype(np.uint8))
            _draw_outline(img, poly)
    return img
