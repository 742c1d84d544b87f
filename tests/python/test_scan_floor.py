"""A floor (or wall) left in a scan, found and taken out (core/scan_floor.py), on closed-form meshes:
a standing "body" (an ellipsoid, millimetres, feet at z = 0) and flat grids beside it."""
import numpy as np
import pytest

from bodymodel.core import scan_floor
from bodymodel.core.pipeline import RegistrationOptions
from bodymodel.core.scan_floor import find_floors

from test_refine import icosphere


def body():
    v, f = icosphere(4)
    return v * np.array([250.0, 150.0, 900.0]) + np.array([0.0, 0.0, 900.0]), f


def grid(centre, u, v, half, step):
    """A square of triangles, half-width `half`, in the plane spanned by unit u, v, facing u x v."""
    s = np.arange(-half, half + 1e-9, step)
    a, b = np.meshgrid(s, s, indexing="ij")
    P = np.asarray(centre, float) + a.reshape(-1, 1) * np.asarray(u, float) + b.reshape(-1, 1) * np.asarray(v, float)
    n = len(s)
    idx = np.arange(n * n).reshape(n, n)
    q = np.stack([idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()], 1)
    return P, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]).astype(np.int32)


def with_parts(V, F, *parts):
    Vs, Fs, off = [V], [F], len(V)
    for P, G in parts:
        Vs.append(P)
        Fs.append(G + off)
        off += len(P)
    return np.concatenate(Vs), np.concatenate(Fs)


X, Y, Z = np.eye(3)


def floor_under(vertices, landmarks, *, half=600.0, step=20.0, gap=1.0, seed=0):
    """A floor square for a scan (mm): perpendicular to the body's axis (malleoli midpoint -> the
    vertex landmark), `gap` below its lowest point, 0.5 mm of noise, facing up: (P, G)."""
    feet = 0.5 * (np.asarray(landmarks["lateral_malleolus_l"]) + np.asarray(landmarks["lateral_malleolus_r"]))
    up = np.asarray(landmarks["vertex"]) - feet
    up /= np.linalg.norm(up)
    u = np.cross(up, X)
    u /= np.linalg.norm(u)
    v = np.cross(up, u)
    low = float(np.min((np.asarray(vertices) - feet) @ up))
    P, G = grid(feet + (low - gap) * up, u, v, half, step)
    P += np.random.default_rng(seed).normal(0.0, 0.5, (len(P), 1)) * up
    return P, G


def floor_at(z, half=600.0, step=20.0):
    return grid([0.0, 0.0, z], X, Y, half, step)


def test_a_floor_under_the_feet_is_found_and_only_it_is_taken_out():
    V, F = body()
    rng = np.random.default_rng(3)
    P, G = floor_at(-1.0)
    P[:, 2] += rng.normal(0.0, 0.5, len(P))   # scanner noise on the floor
    SV, SF = with_parts(V, F, (P, G))
    found = find_floors(SV, SF, V, F)
    assert found is not None
    planes, keep = found
    assert len(planes) == 1
    assert abs(planes[0].normal @ Z) > 0.999 and planes[0].normal[2] > 0   # towards the body
    assert abs(planes[0].point[2] + 1.0) < 1.0
    assert keep.shape == (len(SF),)
    np.testing.assert_array_equal(keep[:len(F)], True)       # the body whole
    np.testing.assert_array_equal(keep[len(F):], False)      # the floor gone, near the feet too
    assert planes[0].removed_faces == len(G)
    assert planes[0].to_dict()["removed_faces"] == len(G)


def test_a_floor_and_a_wall_are_both_found():
    V, F = body()
    wall = grid([0.0, 165.0, 900.0], X, Z, 900.0, 25.0)   # 15 mm behind the back, facing it (-y)
    SV, SF = with_parts(V, F, floor_at(-1.0), wall)
    planes, keep = find_floors(SV, SF, V, F)
    normals = sorted(tuple(np.round(p.normal, 2)) for p in planes)
    assert normals == [(0.0, -1.0, 0.0), (0.0, 0.0, 1.0)]
    np.testing.assert_array_equal(keep[:len(F)], True)
    np.testing.assert_array_equal(keep[len(F):], False)


@pytest.mark.parametrize("case", ["no floor", "through the body", "far below", "a small patch"])
def test_what_is_no_floor_is_left_alone(case):
    V, F = body()
    parts = {"no floor": (),
             "through the body": (floor_at(900.0),),        # a plane cutting the body in two
             "far below": (floor_at(-300.0),),              # nowhere near the body (beyond FAR_FRACTION)
             "a small patch": (grid([600.0, 0.0, -1.0], X, Y, 30.0, 10.0),)}[case]
    SV, SF = with_parts(V, F, *parts)
    assert find_floors(SV, SF, V, F) is None


def test_the_body_alone_is_never_taken_for_a_floor_even_with_flat_soles():
    V, F = body()
    V = V.copy()
    V[V[:, 2] < 20.0, 2] = 20.0      # a flat sole, 0.05 m^2 lying on a plane
    assert find_floors(V, F, V, F) is None


def test_the_floor_choice_follows_the_mode():
    assert RegistrationOptions().resolve().floor == "remove"
    assert RegistrationOptions(mode="paper").resolve().floor == "keep"
    assert RegistrationOptions(floor="keep").resolve().floor == "keep"
    assert RegistrationOptions(mode="paper", floor="remove").resolve(robust_steps_in_paper="drop").floor == "keep"
    with pytest.raises(ValueError, match="paper"):
        RegistrationOptions(mode="paper", floor="remove").resolve()
    with pytest.raises(ValueError, match="floor"):
        RegistrationOptions(floor="sometimes").resolve()


def test_constants_are_fractions_of_the_body():
    # the thresholds are relative to the body's size, so a scan in metres behaves like one in mm
    V, F = body()
    SV, SF = with_parts(V, F, floor_at(-1.0))
    mm = find_floors(SV, SF, V, F)
    m = find_floors(SV / 1000.0, SF, V / 1000.0, F)
    assert m is not None and mm is not None
    np.testing.assert_array_equal(m[1], mm[1])
    assert 0 < scan_floor.FAR_FRACTION < 0.1
