"""Non-rigid ICP wrapper (core/refine.py) and the pipeline's refine option, on closed-form meshes."""
import numpy as np
import pytest

from bodymodel.core.correspondence import RayScene
from bodymodel.core.mesh_io import Mesh
from bodymodel.core.pipeline import RegistrationOptions, Template, register_scan
from bodymodel.core.refine import LandmarkAnchors, nicp_options, refine_nicp


def icosphere(levels=3):
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    v = [np.array(p, float) / np.linalg.norm(p) for p in v]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    for _ in range(levels):
        mid, g = {}, []

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = v[a] + v[b]
                v.append(p / np.linalg.norm(p))
                mid[key] = len(v) - 1
            return mid[key]
        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            g += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = g
    return np.array(v), np.array(f, np.int32)


def affine(v):
    a = np.array([[1.2, 0.1, 0.0], [-0.05, 0.9, 0.1], [0.0, 0.05, 1.1]])
    return v @ a.T + np.array([0.3, -0.2, 0.1])


def test_refine_recovers_an_affine_deformation():
    v, f = icosphere(3)
    target = affine(v)
    scene = RayScene(target, f)
    anchors = LandmarkAnchors.on_mesh(v, f, v[:12])
    np.testing.assert_allclose(anchors.positions(v, f), v[:12], atol=1e-9)
    res = refine_nicp(scene, v, f, anchors, target[:12], nicp_options(max_distance=1.0, iterations_per_stage=10))
    assert np.linalg.norm(res.vertices - target, axis=1).max() < 2e-3
    assert res.matched_fraction > 0.99
    assert set(res.seconds) == {"match_s", "factorize_s", "solve_s"}


def test_refine_checks_its_input():
    v, f = icosphere(1)
    scene = RayScene(v, f)
    anchors = LandmarkAnchors.on_mesh(v, f, v[:6])
    with pytest.raises(ValueError, match="landmark targets"):
        refine_nicp(scene, v, f, anchors, v[:5])
    with pytest.raises(ValueError, match="stiffness"):
        refine_nicp(scene, v, f, anchors, v[:6], nicp_options(stiffness=()))
    with pytest.raises(ValueError, match="rest shape"):
        refine_nicp(scene, v, f, anchors, v[:6], rest=v[:-1])


def test_pipeline_refine_option():
    with pytest.raises(ValueError, match="unknown refinement"):
        RegistrationOptions(refine="magic").validate()
    with pytest.raises(ValueError, match="mode robust"):
        RegistrationOptions(refine="nicp", mode="paper").validate()
    v, f = icosphere(3)
    target = affine(v)
    landmarks = {f"lm{i}": v[i] for i in range(12)}
    scan_landmarks = {f"lm{i}": target[i] for i in range(12)}
    template = Template(mesh=Mesh(vertices=np.ascontiguousarray(v), faces=f), landmarks=landmarks)
    scan = Mesh(vertices=np.ascontiguousarray(target), faces=f)
    res = register_scan(template, scan, scan_landmarks, RegistrationOptions(refine="nicp"))
    assert np.linalg.norm(res.vertices - target, axis=1).max() < 5e-3
    assert res.stats["refine"]["method"] == "nicp" and "refine_s" in res.timings


def test_stiffness_schedules_parse_and_must_go_from_stiff_to_soft():
    from bodymodel.core.refine import DEFAULT_STIFFNESS, PRIOR_STIFFNESS, parse_stiffness
    assert parse_stiffness("30, 10,5,2") == (30.0, 10.0, 5.0, 2.0)
    assert tuple(nicp_options().stiffness) == DEFAULT_STIFFNESS and len(PRIOR_STIFFNESS) >= 1
    for bad, msg in (("5,10", "stiff to soft"), ("", "at least one"), ("3,x", "commas"), ("3,0", "> 0")):
        with pytest.raises(ValueError, match=msg):
            parse_stiffness(bad)


def test_nicp_round_one_takes_the_shorter_schedule_only_when_model_prior_rounds_follow():
    """RegistrationOptions.resolve decides the NICP schedule (the CLI passes --rounds through)."""
    from bodymodel.core.pipeline import RegistrationOptions
    from bodymodel.core.refine import DEFAULT_STIFFNESS, ROUND_ONE_STIFFNESS

    def schedule(**kw):
        return RegistrationOptions(**kw).resolve().nicp_stiffness
    assert schedule(refine="nicp") == DEFAULT_STIFFNESS                 # single pass
    assert schedule(refine="nicp", rounds=3) == ROUND_ONE_STIFFNESS
    assert schedule(refine="nicp", rounds=3, nicp_stiffness=(8.0, 2.0)) == (8.0, 2.0)
    # the default refinement (the smooth fit) has no stiffness schedule to shorten
    assert schedule(rounds=3) == ()
    assert len(ROUND_ONE_STIFFNESS) < len(nicp_options().stiffness)


def test_default_registration_does_not_depend_on_how_the_scan_file_lists_its_vertices():
    # the same scan written with its vertices and faces in another order (scanners and tools write
    # them in every order), or unwelded (every face its own three vertices, as a triangle soup or a
    # texture atlas's seams have them) registers to the same shape: the scan -> template samples
    # follow the surface (a Z-order curve), not the vertex numbering, and the fit's rims are where
    # the surface ends, not where the file repeats a vertex
    v, f = icosphere(4)
    target = affine(v)
    target = target + 0.02 * np.sin(5.0 * target[:, [1]]) * np.array([1.0, 0.0, 0.0])
    landmarks = {f"lm{i}": v[i] for i in range(12)}
    scan_landmarks = {f"lm{i}": target[i] for i in range(12)}
    template = Template(mesh=Mesh(vertices=np.ascontiguousarray(v), faces=f), landmarks=landmarks)
    rng = np.random.default_rng(3)
    perm = rng.permutation(len(target))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    shuffled = Mesh(vertices=np.ascontiguousarray(target[perm]),
                    faces=np.ascontiguousarray(inv[f][rng.permutation(len(f))], dtype=np.int32))
    a = register_scan(template, Mesh(vertices=np.ascontiguousarray(target), faces=f), scan_landmarks,
                      RegistrationOptions())
    b = register_scan(template, shuffled, scan_landmarks, RegistrationOptions())
    soup = Mesh(vertices=np.ascontiguousarray(target[f.reshape(-1)]),
                faces=np.arange(3 * len(f), dtype=np.int32).reshape(-1, 3))
    c = register_scan(template, soup, scan_landmarks, RegistrationOptions())
    assert np.linalg.norm(a.vertices - target, axis=1).mean() < 0.02   # a registration worth comparing (size ~2)
    np.testing.assert_allclose(b.vertices, a.vertices, atol=1e-6)
    np.testing.assert_allclose(c.vertices, a.vertices, atol=1e-6)


def test_a_scan_inside_out_or_wound_every_which_way_registers_as_the_outward_one():
    # a scan exported inside out (a mirrored export, reversed winding) or with its faces wound at
    # random would fail every normal test of the matching (the rays hit ~1 % and QA refuses it);
    # its faces are wound outward first, and the registration is the outward scan's
    v, f = icosphere(4)
    target = affine(v) + 0.02 * np.sin(5.0 * affine(v)[:, [1]]) * np.array([1.0, 0.0, 0.0])
    landmarks = {f"lm{i}": v[i] for i in range(12)}
    scan_landmarks = {f"lm{i}": target[i] for i in range(12)}
    template = Template(mesh=Mesh(vertices=np.ascontiguousarray(v), faces=f), landmarks=landmarks)
    rng = np.random.default_rng(5)
    outward = register_scan(template, Mesh(vertices=np.ascontiguousarray(target), faces=f), scan_landmarks,
                            RegistrationOptions())
    assert outward.stats["orientation"] is None
    for name, turn in {"inside out": np.ones(len(f), bool), "mixed": rng.random(len(f)) < 0.5}.items():
        g = f.copy()
        g[turn] = g[turn][:, ::-1]
        res = register_scan(template, Mesh(vertices=np.ascontiguousarray(target), faces=g), scan_landmarks,
                            RegistrationOptions())
        assert res.stats["orientation"]["faces_turned"] in (int(turn.sum()), len(f) - int(turn.sum())), name
        assert res.stats["qa"]["passed"], name
        np.testing.assert_allclose(res.vertices, outward.vertices, atol=1e-9, err_msg=name)


def test_a_scan_surface_made_once_gives_every_fit_onto_the_scan_its_own_answer():
    """The coarse and the detailed level share the scan's surface (refine._fit_coarse_to_fine):
    a fit given it must equal the fit that makes its own, to the last bit; one made for another
    scan is refused with a sentence."""
    from bodymodel.core.refine import _fit_one_level, _lib, surface_fit_options
    v, f = icosphere(3)
    target = affine(v)
    scene = RayScene(target, f)
    anchors = LandmarkAnchors.on_mesh(v, f, v[:12])
    surface = _lib().scan_surface(scene._native)
    own = _fit_one_level(scene, v, f, anchors, target[:12], surface_fit_options())
    given = _fit_one_level(scene, v, f, anchors, target[:12], surface_fit_options(), surface)
    assert np.linalg.norm(own.vertices - v, axis=1).max() > 0.1      # the fit did move the template
    np.testing.assert_array_equal(given.vertices, own.vertices)
    other_v, other_f = icosphere(2)
    with pytest.raises(ValueError, match="made for another scan"):
        _fit_one_level(RayScene(affine(other_v), other_f), v, f, anchors, target[:12], surface_fit_options(), surface)
