"""Mass properties against analytic primitives (with the mesh discretisation error
computed, not guessed) and against trimesh's independent implementation."""

import numpy as np
import pytest
import trimesh

from drake_twin.errors import DrakeTwinError
from drake_twin.twin.inertia import mass_properties

RHO = 1000.0


def test_box_is_exact():
    a, b, c = 0.1, 0.06, 0.04
    mesh = trimesh.creation.box(extents=(a, b, c))
    mesh.apply_translation([0.3, -0.2, 0.5])
    mp = mass_properties(mesh, RHO)
    m = RHO * a * b * c
    # A box mesh is the box: only float rounding remains (1e-9 relative).
    assert mp.mass == pytest.approx(m, rel=1e-9)
    np.testing.assert_allclose(mp.p_OCom, [0.3, -0.2, 0.5], atol=1e-12)
    expected = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(mp.I_Com, expected, rtol=1e-9, atol=1e-15)
    assert mp.watertight and mp.method == "solid"


def test_cylinder_matches_polygon_prism_and_circle():
    n, r, h = 64, 0.04, 0.12
    mesh = trimesh.creation.cylinder(radius=r, height=h, sections=n)
    mp = mass_properties(mesh, RHO)
    # The mesh is a prism over a regular n-gon inscribed in the circle: area factor
    # (n / 2π) sin(2π / n) = 0.99839 for n = 64 (exact for the mesh).
    factor = n / (2 * np.pi) * np.sin(2 * np.pi / n)
    m_true = RHO * np.pi * r * r * h
    assert mp.mass == pytest.approx(m_true * factor, rel=1e-9)
    # Polar moment of a regular n-gon of circumradius r: A r^2 / 6 (1 + 2 cos^2(π/n)).
    Izz = mp.mass * r * r / 6 * (1 + 2 * np.cos(np.pi / n) ** 2)
    assert mp.I_Com[2, 2] == pytest.approx(Izz, rel=1e-9)
    # Ixx = Izz / 2 + m h^2 / 12 holds for any prism whose cross-section has equal
    # in-plane moments (true for a regular polygon, n >= 3).
    assert mp.I_Com[0, 0] == pytest.approx(Izz / 2 + mp.mass * h * h / 12, rel=1e-9)
    # Against the true circle the error is the discretisation: 0.16 % in mass,
    # and 1 - (1 + 2cos^2(π/n))/3 · factor... bounded by 0.4 % in Izz for n = 64.
    assert mp.mass == pytest.approx(m_true, rel=1 - factor + 1e-9)
    assert mp.I_Com[2, 2] == pytest.approx(m_true * r * r / 2, rel=4e-3)
    np.testing.assert_allclose(mp.p_OCom, 0.0, atol=1e-12)


def test_icosphere_is_bounded_by_inscribed_and_circumscribed_balls():
    r = 0.05
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=r)
    mp = mass_properties(mesh, RHO)
    # All vertices lie on the sphere, so the convex polyhedron is inside the ball of
    # radius r and contains the ball of radius h = min face-plane distance. Volume and
    # the polar integral ∫(x²+y²) are monotone in set inclusion: rigorous bounds.
    h = np.min(np.abs(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0])))
    vol = lambda s: 4 / 3 * np.pi * s ** 3  # noqa: E731
    assert vol(h) <= mp.volume <= vol(r)
    I_ball = lambda s: 2 / 5 * RHO * vol(s) * s * s  # noqa: E731
    assert I_ball(h) <= mp.I_Com[2, 2] <= I_ball(r)
    # The polyhedron keeps the icosahedral symmetry: isotropic inertia, COM at 0
    # (1e-9 relative: rounding only).
    np.testing.assert_allclose(np.diag(mp.I_Com), mp.I_Com[0, 0], rtol=1e-9)
    np.testing.assert_allclose(mp.p_OCom, 0.0, atol=1e-12)


def _blob(seed: int, subdivisions: int = 3) -> trimesh.Trimesh:
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = mesh.vertices
    radius = 0.05 * (1 + 0.3 * np.sin(3 * v[:, 0] + rng.uniform(0, 6)) * np.cos(2 * v[:, 1]) + 0.2 * v[:, 2] ** 3)
    return trimesh.Trimesh(v * radius[:, None] * np.array([1.5, 1.0, 0.7]) + [0.1, 0.2, 0.3], mesh.faces)


@pytest.mark.parametrize("mesh", [_blob(0), _blob(1), trimesh.creation.torus(0.08, 0.02)], ids=["blob0", "blob1", "torus"])
def test_against_trimesh_on_non_primitive_meshes(mesh):
    assert mesh.is_watertight
    mp = mass_properties(mesh, RHO)
    mesh.density = RHO
    # Both are exact integrals over the same polyhedron, computed by different code:
    # agreement to rounding (1e-8 relative) is expected.
    assert mp.mass == pytest.approx(mesh.mass, rel=1e-8)
    np.testing.assert_allclose(mp.p_OCom, mesh.center_mass, atol=1e-10)
    np.testing.assert_allclose(mp.I_Com, mesh.moment_inertia, rtol=1e-8, atol=1e-8 * np.abs(mesh.moment_inertia).max())


def _winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number (van Oosterom-Strackee solid angles); ~1 inside."""
    total = np.zeros(len(points))
    for tri in mesh.triangles:
        a, b, c = (tri[k] - points for k in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la \
            + np.einsum("ij,ij->i", c, a) * lb
        total += 2 * np.arctan2(num, den)
    return total / (4 * np.pi)


def test_monte_carlo_blob():
    mesh = _blob(2, subdivisions=2)
    mp = mass_properties(mesh, RHO)
    rng = np.random.default_rng(0)
    lo, hi = mesh.bounds
    n = 20_000
    p = rng.uniform(lo, hi, size=(n, 3))
    inside = _winding_number(mesh, p) > 0.5
    frac = inside.mean()
    vol_mc = frac * np.prod(hi - lo)
    # Binomial standard error of the inside fraction; 4 sigma.
    se = np.sqrt(frac * (1 - frac) / n) * np.prod(hi - lo)
    assert abs(mp.volume - vol_mc) < 4 * se
    com_mc = p[inside].mean(axis=0)
    # COM standard error per axis = spread / sqrt(n_inside), spread < 0.05 m here; 4 sigma.
    assert np.all(np.abs(mp.p_OCom - com_mc) < 4 * 0.05 / np.sqrt(inside.sum()))


def test_inverted_winding_gives_same_result():
    mesh = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    flipped = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    a, b = mass_properties(mesh, RHO), mass_properties(flipped, RHO)
    assert b.mass == pytest.approx(a.mass, rel=1e-12)  # rounding only
    np.testing.assert_allclose(b.I_Com, a.I_Com, rtol=1e-9)


def test_open_mesh_falls_back_to_convex_hull(caplog):
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    open_mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[:-2], process=False)  # top removed
    with caplog.at_level("WARNING"):
        mp = mass_properties(open_mesh, RHO)
    assert mp.method == "convex_hull" and not mp.watertight
    assert "not watertight" in caplog.text
    assert mp.mass == pytest.approx(RHO * 1e-3, rel=1e-9)  # hull of the box is the box


def test_thin_spherical_shell():
    r, t, rho = 0.05, 0.001, 2700.0
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=r)
    mp = mass_properties(mesh, rho, shell_thickness=t)
    # Area of the inscribed icosphere (subdivision 4) is within 0.5 % of 4πr²
    # (chord sagitta ~ (edge/r)² / 8 with edge ≈ r/13); thin-shell I = 2/3 m r².
    assert mp.method == "shell"
    assert mp.mass == pytest.approx(rho * t * 4 * np.pi * r * r, rel=5e-3)
    assert mp.I_Com[0, 0] == pytest.approx(2 / 3 * mp.mass * r * r, rel=5e-3)
    assert mp.volume == pytest.approx(4 / 3 * np.pi * r ** 3, rel=5e-3)


def test_thin_box_shell_is_exact():
    a, b, c, t, rho = 0.2, 0.1, 0.05, 0.0015, 700.0
    mesh = trimesh.creation.box(extents=(a, b, c))
    mp = mass_properties(mesh, rho, shell_thickness=t)
    s = rho * t  # kg per m^2
    # Each face is a lamina: exact sum of plate moments (rounding only).
    faces = [(b * c, (0, b, c), a / 2, 0), (a * c, (a, 0, c), b / 2, 1), (a * b, (a, b, 0), c / 2, 2)]
    Ixx = 0.0
    for area, dims, offset, axis in faces:
        m = s * area
        d = np.array(dims, dtype=float)
        # lamina moment about x through its centre + parallel axis, two faces.
        I_own = m / 12 * (d[1] ** 2 + d[2] ** 2)
        shift = offset ** 2 if axis != 0 else 0.0
        Ixx += 2 * (I_own + m * shift)
    assert mp.mass == pytest.approx(s * 2 * (a * b + b * c + a * c), rel=1e-9)
    assert mp.I_Com[0, 0] == pytest.approx(Ixx, rel=1e-9)


@pytest.mark.parametrize("density, thickness, match", [(0.0, None, "density"), (float("nan"), None, "density"),
                                                       (1000.0, -1.0, "shell_thickness")])
def test_bad_input(density, thickness, match):
    with pytest.raises(DrakeTwinError, match=match):
        mass_properties(trimesh.creation.box(), density, shell_thickness=thickness)


def test_degenerate_mesh():
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]], process=False)
    with pytest.raises(DrakeTwinError, match="faces"):
        mass_properties(flat, 1000.0)
