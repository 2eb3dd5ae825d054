"""Ray-set properties: unit directions, the cosine distribution, shadow rays reaching the light,
inside origins inside, grazing angles, determinism by seed."""

from __future__ import annotations

import numpy as np
import pytest

from dispbench.datasets import RAYSETS, make_rays, make_scene
from dispbench.datasets.raysets import bounding_sphere

from conftest import shared_scene


@pytest.fixture(scope="module")
def scene():
    return shared_scene("bumpy")


def _hits(n: int = 5000, seed: int = 3):
    """Synthetic hit points and normals on the unit sphere."""
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d, d.copy()


def _all(scene):
    p, n = _hits(2000)
    return {
        "primary": make_rays("primary", scene, width=40, height=30),
        "shadow": make_rays("shadow", scene, points=p, normals=n),
        "ao": make_rays("ao", scene, points=p, normals=n, per_point=2),
        "bounce": make_rays("bounce", scene, points=p, normals=n),
        "random": make_rays("random", scene, count=3000),
        "grazing": make_rays("grazing", scene, count=3000),
        "inside": make_rays("inside", scene, count=3000),
    }


def test_every_registered_set_is_covered(scene) -> None:
    assert set(_all(scene)) == set(RAYSETS)
    assert all(rs.description for rs in RAYSETS.values())


@pytest.mark.parametrize("name", sorted(RAYSETS))
def test_unit_directions(scene, name: str) -> None:
    r = _all(scene)[name]
    np.testing.assert_allclose(np.linalg.norm(r.directions, axis=1), 1.0, atol=1e-12)


def test_primary_one_per_pixel(scene) -> None:
    r = make_rays("primary", scene, width=40, height=30)
    assert len(r) == 1200
    eye = np.broadcast_to(scene.meta["camera"]["eye"], (1200, 3))
    np.testing.assert_array_equal(r.origins, eye)


def test_ao_cosine_weighted(scene) -> None:
    p, n = _hits(20000)
    r = make_rays("ao", scene, points=p, normals=n, seed=1)
    cos = np.einsum("ij,ij->i", r.directions, n)
    assert (cos > 0).all()
    # Cosine-weighted: E[cos] = 2/3, sd of cos = sqrt(1/18); 20,000 samples give sd 0.0017.
    assert abs(cos.mean() - 2 / 3) < 0.007
    # and E[cos^2] = 1/2 (a uniform hemisphere would give 1/3)
    assert abs((cos**2).mean() - 0.5) < 0.007
    # Origins lifted off the surface along the normal by the secondary-ray rule.
    from dispbench.datasets.secondary import offset_distance, offset_extent
    np.testing.assert_allclose(np.einsum("ij,ij->i", r.origins - p, n),
                               offset_distance(p, offset_extent(scene)))
    r2 = make_rays("ao", scene, points=p, normals=n, seed=1, offset=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", r2.origins - p, n), 1e-6 * scene.size)


def test_shadow_rays_reach_the_light(scene) -> None:
    p, n = _hits()
    r = make_rays("shadow", scene, points=p, normals=n)
    end = r.origins + r.directions * r.t_max[:, None]
    light = np.asarray(scene.meta["light"])
    np.testing.assert_allclose(end, np.broadcast_to(light, end.shape), atol=1e-6)
    assert (r.t_max < np.linalg.norm(light - r.origins, axis=1)).all()  # stops short


def test_inside_origins_inside(scene) -> None:
    r = make_rays("inside", scene, count=2000)
    # bumpy is star-shaped about the centre: h > -radius keeps the origin strictly inside.
    inradius = np.linalg.norm(scene.vertices[scene.faces].mean(axis=1), axis=1).min()
    assert (np.linalg.norm(r.origins, axis=1) < 0.5 * inradius).all()
    # Directions uniform on the sphere: the mean direction is near zero.
    assert np.linalg.norm(r.directions.mean(axis=0)) < 0.1
    with pytest.raises(ValueError, match="closed scene"):
        make_rays("inside", make_scene("texture-plane", use_cache=False))


def test_random_rays_are_chords_of_the_bounding_sphere(scene) -> None:
    r = make_rays("random", scene, count=4000)
    c, R = bounding_sphere(scene)
    np.testing.assert_allclose(np.linalg.norm(r.origins - c, axis=1), 1.01 * R, rtol=1e-12)
    # Each direction points into the sphere (an incoherent set: many distinct directions).
    assert ((c - r.origins) * r.directions).sum(axis=1).min() > 0
    assert np.abs(r.directions @ r.directions.T[:, :50]).mean() < 0.6


def test_grazing_angles(scene) -> None:
    r = make_rays("grazing", scene, count=4000, max_angle_deg=5.0)
    # Recover each ray's target point and the interpolated normal there: the ray is within
    # 5 degrees of the tangent plane and heads into the surface.
    back = 0.1 * scene.size
    target = r.origins + back * r.directions
    assert np.isfinite(target).all()
    # The generator draws faces then barycentrics first: replay them to get the normals.
    rng = np.random.default_rng(0)
    fid = rng.integers(0, scene.num_faces, 4000)
    b = rng.dirichlet([1.0, 1.0, 1.0], size=4000)
    n = np.einsum("ij,ijk->ik", b, scene.normals[scene.faces[fid]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    s = np.einsum("ij,ij->i", r.directions, n)
    assert (s <= 1e-12).all() and (s >= -np.sin(np.radians(5.0)) - 1e-12).all()


@pytest.mark.parametrize("name", ["random", "grazing", "inside", "ao"])
def test_deterministic_by_seed(scene, name: str) -> None:
    kw = {"count": 500} if name != "ao" else dict(zip(("points", "normals"), _hits(500),
                                                      strict=True))
    a = make_rays(name, scene, seed=4, **kw)
    b = make_rays(name, scene, seed=4, **kw)
    c = make_rays(name, scene, seed=5, **kw)
    np.testing.assert_array_equal(a.directions, b.directions)
    np.testing.assert_array_equal(a.origins, b.origins)
    assert not np.array_equal(a.directions, c.directions)


def test_bad_inputs(scene) -> None:
    with pytest.raises(ValueError, match="unknown ray set 'laser'"):
        make_rays("laser", scene)
    with pytest.raises(ValueError, match=r"normals: row 1 is zero"):
        make_rays("shadow", scene, points=np.ones((2, 3)), normals=[[0, 0, 1], [0, 0, 0]])


def test_every_rayset_parameter_is_checked() -> None:
    """Each keyword parameter of each ray set has a checker, its default passes it, and a
    wrong type is refused naming the set and the parameter, also without a scene (as a
    suite is checked when it is read)."""
    import inspect

    from dispbench.datasets.raysets import RAYSETS, check_rayset_params

    for name, rs in RAYSETS.items():
        spec = rs.make.param_spec
        for p in inspect.signature(rs.make).parameters.values():
            if p.default is inspect.Parameter.empty:
                continue  # scene, points, normals
            assert p.name in spec, f"{name}: {p.name} is not checked"
            if p.default is not None:
                spec[p.name](p.name, p.default)
            with pytest.raises(ValueError, match=rf"ray set '{name}': {p.name}: "):
                check_rayset_params(name, {p.name: object()})
