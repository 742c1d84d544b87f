"""Quick-look pictures of meshes without Blender: orthographic, flat-shaded, z-buffered.

    render_mesh_grid(path, rows, faces)            grid of shaded front views (e.g. PCs x -3/0/+3 sd)
    render_vertex_scalar(path, V, F, values, ...)  per-vertex heatmap, front and back, colour bar

A small numpy z-buffer rasteriser draws the triangles (about 0.1-0.3 s for 50k triangles
per panel); matplotlib (Agg, imported inside the functions) lays out the figure. Frame: the
body model's (+Z up, the subject facing -Y): the front view looks along +Y, so the subject's
left (+X) is on the right of the picture. The PNG is written atomically (temporary file in the
same folder, then renamed).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .mesh_geometry import face_cross

__all__ = ["grid_size", "rasterize", "render_mesh_grid", "render_vertex_scalar"]

_BACKGROUND = 1.0
_LIGHT = np.array([-0.35, 0.5, 0.8]) / np.linalg.norm([-0.35, 0.5, 0.8])  # view frame: upper left, front


# grid layout in pixels: label column, panel title strip, figure title strip (or margin)
GRID_LABEL_PX = 40
GRID_PANEL_TITLE_PX = 22
GRID_TITLE_PX = 34
GRID_MARGIN_PX = 6


def grid_size(n_rows: int, n_cols: int, panel_px=(360, 180), title: bool = False):
    """(height, width) in pixels of the PNG render_mesh_grid writes; panel (r, c)'s image has its
    top-left pixel at (top + r * (panel_h + GRID_PANEL_TITLE_PX) + GRID_PANEL_TITLE_PX,
    GRID_LABEL_PX + c * panel_w), top = GRID_TITLE_PX if title else GRID_MARGIN_PX."""
    ph, pw = panel_px
    top = GRID_TITLE_PX if title else GRID_MARGIN_PX
    return top + n_rows * (ph + GRID_PANEL_TITLE_PX), GRID_LABEL_PX + n_cols * pw


def _check_mesh(vertices, faces, what="mesh"):
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{what}: vertices must be a (k, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"{what}: faces must be an (m, 3) array of vertex indices, got shape {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError(f"{what}: faces refer to vertex {int(F.max())} but there are only {len(V)} vertices")
    if not np.isfinite(V).all():
        raise ValueError(f"{what}: vertices contain NaN or infinite values")
    return V, F.astype(np.int64)


def _view(V, view):
    """(u, v, depth) screen coordinates: u to the right, v up, depth away from the viewer."""
    if view == "front":      # looking along +Y: subject's left (+X) on the right of the picture
        return V[:, 0], V[:, 2], V[:, 1]
    if view == "back":       # looking along -Y
        return -V[:, 0], V[:, 2], -V[:, 1]
    if view == "side":       # looking along -X (from the subject's left): front (-Y) on the left
        return V[:, 1], V[:, 2], -V[:, 0]
    raise ValueError(f"view must be 'front', 'back' or 'side', got {view!r}")


def rasterize(vertices, faces, *, view="front", bounds=None, size=(400, 200), values=None):
    """Z-buffer render of a triangle mesh.

    vertices (k,3), faces (m,3); bounds = (umin, umax, vmin, vmax) in mesh units mapped onto the
    image (same scale on both axes is the caller's business; default: the mesh's own bounds);
    size = (height, width) pixels. Returns (shade (h,w) float in [0,1], mask (h,w) bool,
    interpolated values (h,w) or None), row 0 at the top.
    """
    V, F = _check_mesh(vertices, faces)
    h, w = int(size[0]), int(size[1])
    u, v, d = _view(V, view)
    if bounds is None:
        bounds = (u.min(), u.max(), v.min(), v.max())
    umin, umax, vmin, vmax = (float(b) for b in bounds)
    sx = (w - 1) / max(umax - umin, 1e-12)
    sy = (h - 1) / max(vmax - vmin, 1e-12)
    px = (u - umin) * sx
    py = (vmax - v) * sy
    # Lambert shading per face with the face normal facing the viewer (two-sided)
    n = face_cross(V, F)
    ln = np.linalg.norm(n, axis=1)
    good = ln > 0
    n = n[good] / ln[good, None]
    F = F[good]
    uu, vv, dd = _view(n, view)
    view_n = np.stack([uu, vv, -dd], axis=1)            # +z towards the viewer
    view_n[view_n[:, 2] < 0] *= -1
    shade_f = 0.18 + 0.82 * np.clip(view_n @ _LIGHT, 0.0, 1.0)

    x0, y0, z0 = px[F[:, 0]], py[F[:, 0]], d[F[:, 0]]
    x1, y1, z1 = px[F[:, 1]], py[F[:, 1]], d[F[:, 1]]
    x2, y2, z2 = px[F[:, 2]], py[F[:, 2]], d[F[:, 2]]
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    keep = np.abs(area) > 1e-12
    bx0 = np.floor(np.minimum(np.minimum(x0, x1), x2)).astype(np.int64)
    by0 = np.floor(np.minimum(np.minimum(y0, y1), y2)).astype(np.int64)
    bx1 = np.ceil(np.maximum(np.maximum(x0, x1), x2)).astype(np.int64)
    by1 = np.ceil(np.maximum(np.maximum(y0, y1), y2)).astype(np.int64)
    keep &= (bx1 >= 0) & (by1 >= 0) & (bx0 < w) & (by0 < h)
    ext = np.maximum(bx1 - bx0, by1 - by0) + 1
    fid_all = np.flatnonzero(keep)

    pix_l, dep_l, fid_l, w_l = [], [], [], []
    # group triangles by bounding-box size (powers of two), one vectorised pass per offset
    sizes = np.ceil(np.log2(np.maximum(ext[fid_all], 1))).astype(int)
    for level in np.unique(sizes):
        ids = fid_all[sizes == level]
        s = 1 << int(level)
        for oy in range(s + 1):
            for ox in range(s + 1):
                X = bx0[ids] + ox
                Y = by0[ids] + oy
                m = (X >= 0) & (X < w) & (Y >= 0) & (Y < h) & (X <= bx1[ids]) & (Y <= by1[ids])
                if not m.any():
                    continue
                i = ids[m]
                X = X[m] + 0.0
                Y = Y[m] + 0.0
                ar = area[i]
                w0 = ((x1[i] - X) * (y2[i] - Y) - (x2[i] - X) * (y1[i] - Y)) / ar
                w1 = ((x2[i] - X) * (y0[i] - Y) - (x0[i] - X) * (y2[i] - Y)) / ar
                w2 = 1.0 - w0 - w1
                eps = -1e-9
                inside = (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
                if not inside.any():
                    continue
                i = i[inside]
                W = np.stack([w0[inside], w1[inside], w2[inside]], axis=1)
                pix_l.append(Y[inside].astype(np.int64) * w + X[inside].astype(np.int64))
                dep_l.append(W[:, 0] * z0[i] + W[:, 1] * z1[i] + W[:, 2] * z2[i])
                fid_l.append(i)
                w_l.append(W)
    shade = np.full(h * w, _BACKGROUND)
    mask = np.zeros(h * w, bool)
    vals = None
    if values is not None:
        values = np.asarray(values, dtype=np.float64).ravel()
        if values.shape[0] != len(V):
            raise ValueError(f"values must have one entry per vertex ({len(V)}), got {values.shape[0]}")
        vals = np.full(h * w, np.nan)
    if pix_l:
        pix = np.concatenate(pix_l)
        dep = np.concatenate(dep_l)
        fid = np.concatenate(fid_l)
        order = np.lexsort((dep, pix))             # nearest fragment first within each pixel
        pix, fid = pix[order], fid[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        p, f = pix[first], fid[first]
        shade[p] = shade_f[f]
        mask[p] = True
        if vals is not None:
            Wsel = np.concatenate(w_l)[order][first]
            vals[p] = np.einsum("ij,ij->i", Wsel, values[F[f]])
    shade = shade.reshape(h, w)
    mask = mask.reshape(h, w)
    return shade, mask, (vals.reshape(h, w) if vals is not None else None)


def _atomic_savefig(fig, path):
    from .mesh_io import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=fig.dpi)
    return path


def _supersampled(V, F, view, bounds, size, ss, values=None):
    shade, mask, vals = rasterize(V, F, view=view, bounds=bounds, size=(size[0] * ss, size[1] * ss),
                                  values=values)
    if ss > 1:
        h, w = size
        shade = shade.reshape(h, ss, w, ss).mean(axis=(1, 3))
        cover = mask.reshape(h, ss, w, ss).mean(axis=(1, 3))
        if vals is not None:
            vv = vals.reshape(h, ss, w, ss)
            fin = np.isfinite(vv)
            cnt = fin.sum(axis=(1, 3))
            tot = np.where(fin, vv, 0.0).sum(axis=(1, 3))
            vals = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)
        mask = cover
    else:
        mask = mask.astype(float)
    return shade, mask, vals


def render_mesh_grid(path, rows: Sequence, faces, *, view="front", panel_px=(360, 180), supersample=2,
                     title=None, color=(0.72, 0.78, 0.88), dpi=100):
    """Write a PNG grid of shaded views of meshes sharing `faces`.

    rows: list of (row_label, [(panel_title, vertices (k,3)), ...]); a panel may also be
    (panel_title, vertices, its_own_faces) to show meshes of different topology (faces may then
    be None). Every panel uses the same scale and the same vertical range (the union of all shapes' bounds), so differences in
    stature or width are visible. faces (m,3). panel_px = (height, width) of one panel image.
    Returns the path written.
    """
    rows = list(rows)
    if not rows or not all(len(r) == 2 and len(r[1]) > 0 for r in rows):
        raise ValueError("rows must be a non-empty list of (label, [(title, vertices), ...]) with panels")
    shapes = []
    for label, panels in rows:
        for panel in panels:
            t, V = panel[0], panel[1]
            Fp = panel[2] if len(panel) > 2 and panel[2] is not None else faces
            if Fp is None:
                raise ValueError(f"panel {label!r}/{t!r} has no faces: pass faces or (title, vertices, faces)")
            shapes.append(_check_mesh(V, Fp, what=f"panel {label!r}/{t!r}"))
    # bounds of the vertices the faces use (a panel may draw only part of a mesh)
    uv = [np.stack(_view(V[np.unique(F)], view)[:2], axis=1) for V, F in shapes]
    lo = np.min([x.min(axis=0) for x in uv], axis=0)
    hi = np.max([x.max(axis=0) for x in uv], axis=0)
    ph, pw = panel_px
    # one scale for all panels: fit the union box into the panel, centred, with a margin
    span_u, span_v = (hi - lo) * 1.06 + 1e-9
    scale = min(pw / span_u, ph / span_v)             # pixels per unit
    cu, cv = (lo + hi) / 2
    bounds = (cu - (pw - 1) / scale / 2, cu + (pw - 1) / scale / 2,
              cv - (ph - 1) / scale / 2, cv + (ph - 1) / scale / 2)

    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    ncols = max(len(p) for _, p in rows)
    nrows = len(rows)
    top_px = GRID_TITLE_PX if title else GRID_MARGIN_PX
    W = GRID_LABEL_PX + ncols * pw                      # exact pixel layout (see grid_size)
    H = top_px + nrows * (ph + GRID_PANEL_TITLE_PX)
    fig = Figure(figsize=((W + 0.01) / dpi, (H + 0.01) / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    col = np.asarray(color, float)
    k = 0
    for r, (label, panels) in enumerate(rows):
        y_top = top_px + r * (ph + GRID_PANEL_TITLE_PX) + GRID_PANEL_TITLE_PX   # image top, px from top
        fig.text(GRID_LABEL_PX / 2 / W, 1.0 - (y_top + ph / 2) / H, str(label), rotation=90,
                 ha="center", va="center", fontsize=10)
        for c, panel in enumerate(panels):
            t = panel[0]
            V, F = shapes[k]
            k += 1
            shade, cover, _ = _supersampled(V, F, view, bounds, (ph, pw), supersample)
            img = np.clip(shade[..., None] * col[None, None, :], 0, 1)
            img = img * cover[..., None] + _BACKGROUND * (1 - cover[..., None])
            ax = fig.add_axes([(GRID_LABEL_PX + c * pw) / W, 1.0 - (y_top + ph) / H, pw / W, ph / H])
            ax.imshow(img, interpolation="nearest", aspect="auto")
            ax.set_xlim(-0.5, pw - 0.5)
            ax.set_ylim(ph - 0.5, -0.5)
            ax.set_title(str(t), fontsize=9, pad=2)
            ax.set_axis_off()
    if title:
        fig.text(0.5, 1.0 - GRID_TITLE_PX / 2 / H, str(title), ha="center", va="center", fontsize=11)
    return _atomic_savefig(fig, path)


def render_vertex_scalar(path, vertices, faces, values, title="", vmin=None, vmax=None, *, cmap="viridis",
                         label="", panel_px=(480, 240), supersample=2, dpi=100):
    """Write a PNG heatmap of per-vertex `values` (k,) on the mesh: front and back views + colour bar.

    Colours are interpolated across triangles and lightly shaded; vmin/vmax default to the
    values' range (NaN values are drawn grey). Returns the path written.
    """
    V, F = _check_mesh(vertices, faces)
    vals = np.asarray(values, dtype=np.float64).ravel()
    if vals.shape[0] != len(V):
        raise ValueError(f"values must have one entry per vertex ({len(V)}), got {vals.shape[0]}")
    finite = vals[np.isfinite(vals)]
    if vmin is None:
        vmin = float(finite.min()) if finite.size else 0.0
    if vmax is None:
        vmax = float(finite.max()) if finite.size else 1.0
    if not vmax > vmin:
        vmax = vmin + 1.0

    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib import colormaps, cm, colors

    cmap_o = colormaps[cmap] if isinstance(cmap, str) else cmap
    norm = colors.Normalize(vmin=vmin, vmax=vmax)
    ph, pw = panel_px
    top_px = GRID_TITLE_PX if title else GRID_MARGIN_PX
    bar_px = 100
    W = 2 * pw + bar_px
    H = top_px + GRID_PANEL_TITLE_PX + ph
    fig = Figure(figsize=((W + 0.01) / dpi, (H + 0.01) / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    u_all = np.concatenate([_view(V, "front")[0], _view(V, "back")[0]])
    lo = np.array([u_all.min(), V[:, 2].min()])
    hi = np.array([u_all.max(), V[:, 2].max()])
    span_u, span_v = (hi - lo) * 1.06 + 1e-9
    scale = min(pw / span_u, ph / span_v)
    cu, cv = (lo + hi) / 2
    bounds = (cu - (pw - 1) / scale / 2, cu + (pw - 1) / scale / 2, cv - (ph - 1) / scale / 2,
              cv + (ph - 1) / scale / 2)
    for j, view in enumerate(("front", "back")):
        shade, cover, vimg = _supersampled(V, F, view, bounds, (ph, pw), supersample, values=vals)
        rgb = cmap_o(norm(np.nan_to_num(vimg, nan=vmin)))[..., :3]
        rgb[~np.isfinite(vimg)] = 0.6
        lit = 0.55 + 0.45 * shade
        img = np.clip(rgb * lit[..., None], 0, 1)
        img = img * cover[..., None] + _BACKGROUND * (1 - cover[..., None])
        ax = fig.add_axes([j * pw / W, 0.0, pw / W, ph / H])
        ax.imshow(img, interpolation="nearest", aspect="auto")
        ax.set_title(view, fontsize=9, pad=2)
        ax.set_axis_off()
    cax = fig.add_axes([(2 * pw + 20) / W, 0.1 * ph / H, 16 / W, 0.8 * ph / H])
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap_o), cax=cax, label=label)
    if title:
        fig.text(0.5, 1.0 - GRID_TITLE_PX / 2 / H, str(title), ha="center", va="center", fontsize=11)
    return _atomic_savefig(fig, path)
