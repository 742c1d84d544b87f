"""bpy-free quick-look rendering: PC grids and per-vertex heatmaps as PNGs."""
from __future__ import annotations

import numpy as np
import pytest

from bodymodel.core import render  # the core has it: a missing module is a failure, not a skip
mpl_image = pytest.importorskip("matplotlib.image")


def icosphere(levels: int = 3):
    """Unit icosphere (vertices (k,3), faces (m,3), outward winding)."""
    t = (1 + 5 ** 0.5) / 2
    V = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    F = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
         (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(levels):
        cache, nf = {}, []

        def mid(i, j):
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = V[i] + V[j]
                V.append(m / np.linalg.norm(m))
                cache[key] = len(V) - 1
            return cache[key]
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        F = nf
    return np.array(V) * 100.0, np.array(F, np.int32)


def foreground_rows(img, bg=0.97):
    """Rows of an RGB(A) image that contain a non-background pixel."""
    rgb = img[..., :3]
    return np.flatnonzero((rgb < bg).any(axis=2).any(axis=1))


def panel(img, r, c, panel_px, title):
    ph, pw = panel_px
    top = render.GRID_TITLE_PX if title else render.GRID_MARGIN_PX
    y0 = top + r * (ph + render.GRID_PANEL_TITLE_PX) + render.GRID_PANEL_TITLE_PX
    x0 = render.GRID_LABEL_PX + c * pw
    return img[y0:y0 + ph, x0:x0 + pw]


def test_sphere_grid_png_has_size_content_and_shows_stature(tmp_path):
    V, F = icosphere(3)
    sd = [-3, 0, 3]
    rows = []
    for k in range(3):
        rows.append((f"PC{k + 1}", [(f"{s:+d}σ", V * (1.0 + (0.1 * s if k == 0 else 0.0) * np.array([0, 0, 1]))
                                     + (0.0 if k != 1 else s * 5.0) * np.array([1, 0, 0])) for s in sd]))
    panel_px = (240, 120)
    out = tmp_path / "sub" / "grid.png"
    path = render.render_mesh_grid(out, rows, F, panel_px=panel_px, title="spheres")
    assert out.is_file() and str(path) == str(out)
    assert not list(out.parent.glob("*.tmp*")), "temporary file left behind"
    img = mpl_image.imread(out)
    assert img.shape[:2] == render.grid_size(3, 3, panel_px, title=True)
    assert img[..., :3].std() > 0.05, "picture is blank"
    # PC1 +3σ is 60% taller than -3σ: same scale in all panels, so it covers more rows
    heights = [len(foreground_rows(panel(img, 0, c, panel_px, True))) for c in range(3)]
    assert heights[0] < heights[1] < heights[2], heights
    assert heights[2] / heights[0] == pytest.approx(1.3 / 0.7, rel=0.08), heights
    # PC2 and PC3 panels have the same height (a shift does not change the size)
    h2 = [len(foreground_rows(panel(img, 1, c, panel_px, True))) for c in range(3)]
    assert max(h2) - min(h2) <= 2, h2
    # every panel is shaded (not a flat silhouette)
    for r in range(3):
        for c in range(3):
            p = panel(img, r, c, panel_px, True)[..., :3]
            fg = (p < 0.97).any(axis=2)
            assert p[fg].std() > 0.03


def test_grid_accepts_meshes_of_different_topology(tmp_path):
    V1, F1 = icosphere(2)
    V2, F2 = icosphere(3)
    out = tmp_path / "mixed.png"
    render.render_mesh_grid(out, [("row", [("a", V1, F1), ("b", V2 * 1.5, F2)])], None, panel_px=(100, 80))
    img = mpl_image.imread(out)
    assert img.shape[:2] == render.grid_size(1, 2, (100, 80))
    h = [len(foreground_rows(panel(img, 0, c, (100, 80), False))) for c in range(2)]
    assert h[1] > h[0] * 1.3


def test_rasterize_silhouette_area_matches_a_disc():
    V, F = icosphere(4)
    shade, mask, _ = render.rasterize(V, F, bounds=(-200, 200, -200, 200), size=(401, 401))
    # the sphere of radius 100 covers pi * 100^2 px (1 px per unit)
    assert mask.sum() == pytest.approx(np.pi * 100 ** 2, rel=0.02)
    assert shade[mask].min() >= 0.0 and shade[mask].max() <= 1.0
    assert shade[~mask].min() == 1.0


def test_rasterize_keeps_the_nearest_surface():
    # two parallel squares: the front one (y = -10) must win everywhere it covers
    sq = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], float) * 50
    V = np.vstack([sq + [0, 10, 0], sq * 0.5 + [0, -10, 0]])
    F = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    vals = np.r_[np.zeros(4), np.ones(4)]
    _, mask, v = render.rasterize(V, F, bounds=(-60, 60, -60, 60), size=(121, 121), values=vals)
    assert v[60, 60] == pytest.approx(1.0)       # centre: the front square
    assert v[60, 15] == pytest.approx(0.0)       # edge: only the back square
    assert not mask[0, 0]


def test_vertex_scalar_heatmap(tmp_path):
    V, F = icosphere(3)
    values = V[:, 0]
    out = tmp_path / "heat.png"
    render.render_vertex_scalar(out, V, F, values, "x coordinate", -100, 100, label="mm", panel_px=(200, 100))
    img = mpl_image.imread(out)
    assert img.shape[0] > 200 and img.shape[1] > 200
    rgb = img[..., :3]
    assert rgb.std() > 0.05
    # colourful, not grey: the viridis ends differ strongly
    assert (rgb.max(axis=2) - rgb.min(axis=2)).max() > 0.4


def test_bad_input_is_a_clear_value_error(tmp_path):
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="vertices"):
        render.render_mesh_grid(tmp_path / "x.png", [("r", [("a", V[:, :2])])], F)
    with pytest.raises(ValueError, match="one entry per vertex"):
        render.render_vertex_scalar(tmp_path / "y.png", V, F, np.zeros(3), "t", 0, 1)
    with pytest.raises(ValueError, match="rows"):
        render.render_mesh_grid(tmp_path / "z.png", [], F)
    assert not list(tmp_path.glob("*.png"))
