"""A quad cage template from a dense mesh, in headless Blender (QuadriFlow), fitted so that its
Catmull-Clark refinement lies on the mesh.

    blender -b --factory-startup --python-exit-code 1 --python blend-samples/make_cage.py -- \
        --mesh blend-samples/mannequins/scans/mq000.ply --faces 500 --level 2 \
        --out blend-samples/cages/mq000_cage.obj [--voxel-mm 0]

Steps: read the mesh (bodymodel.core.mesh_io), optionally fill its holes (--fill-holes: scans;
QuadriFlow wants a closed manifold) and voxel-remesh it, QuadriFlow to about --faces quads, then alternate closest points of
the level-L refined vertices on the ORIGINAL mesh and the sparse cage fit
(bodymodel.core.subdivision.fit_cage_to_mesh). Writes the cage (.obj, quads kept) and copies the
mesh's landmarks beside it (<out stem>.landmarks.json) when the mesh has some.
"""
import argparse
import shutil
import sys
import time
from pathlib import Path

import bpy
import numpy as np

REPO = Path(__file__).resolve().parents[1]
for p in (REPO / "addon", REPO / "build" / "python"):
    if str(p) not in sys.path:
        sys.path.append(str(p))

from bodymodel.core.landmarks import find_landmark_file  # noqa: E402
from bodymodel.core.mesh_io import read_mesh  # noqa: E402
from bodymodel.core.subdivision import Cage, SubdivisionTemplate, fit_cage_to_mesh, write_cage  # noqa: E402


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--faces", type=int, default=500, help="QuadriFlow target face count")
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--voxel-mm", type=float, default=0.0, help="voxel remesh first (0 = no)")
    ap.add_argument("--fill-holes", action="store_true",
                    help="fill the mesh's holes first (scans: QuadriFlow wants a closed surface)")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--mu", type=float, default=1e-2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-distance", type=float, default=float("inf"),
                    help="fit: refined vertices farther from the mesh keep their place (scan holes)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    mesh = read_mesh(args.mesh)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    me = bpy.data.meshes.new("dense")
    me.vertices.add(mesh.vertices.shape[0])
    me.vertices.foreach_set("co", mesh.vertices.astype(np.float32).ravel())
    me.loops.add(mesh.faces.size)
    me.loops.foreach_set("vertex_index", mesh.faces.astype(np.int32).ravel())
    me.polygons.add(mesh.faces.shape[0])
    me.polygons.foreach_set("loop_start", np.arange(0, mesh.faces.size, 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(mesh.faces.shape[0], 3, dtype=np.int32))
    me.update()
    me.validate()
    ob = bpy.data.objects.new("dense", me)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    if args.fill_holes:
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        bpy.ops.mesh.fill_holes(sides=0)
        bpy.ops.mesh.select_all(action="SELECT")
        bpy.ops.mesh.quads_convert_to_tris()
        bpy.ops.object.mode_set(mode="OBJECT")
    if args.voxel_mm > 0:
        me.remesh_voxel_size = args.voxel_mm
        bpy.ops.object.voxel_remesh()
    r = bpy.ops.object.quadriflow_remesh(target_faces=args.faces, seed=args.seed, use_mesh_symmetry=False,
                                         use_preserve_sharp=False, use_preserve_boundary=False)
    if r != {"FINISHED"}:
        raise SystemExit(f"QuadriFlow failed on {args.mesh}: {r}")
    q = ob.data
    V = np.empty(len(q.vertices) * 3, dtype=np.float32)
    q.vertices.foreach_get("co", V)
    polys = [list(p.vertices) for p in q.polygons]
    cage = Cage.from_polygons(V.reshape(-1, 3).astype(np.float64), polys)
    counts = np.bincount(cage.face_counts)
    print(f"QuadriFlow: {cage.n_vertices} vertices, {cage.n_faces} faces "
          f"({dict((k, int(c)) for k, c in enumerate(counts) if c)} by corner count)")
    tmpl = SubdivisionTemplate(cage, args.level, mu=args.mu)
    C, stats = fit_cage_to_mesh(tmpl, mesh.vertices, mesh.faces, iterations=args.iterations,
                                max_distance=args.max_distance)
    print(f"fit to the mesh: rms per iteration {['%.3f' % r for r in stats['rms_before']]}, final mean "
          f"distance {stats['final_mean_distance']:.3f}, max {stats['final_max_distance']:.3f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_cage(out, cage.with_vertices(C))
    lm = find_landmark_file(Path(args.mesh))
    if lm is not None:
        shutil.copyfile(lm, out.with_name(out.stem + ".landmarks.json"))
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
