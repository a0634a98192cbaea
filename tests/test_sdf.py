"""drake_twin.twin.sdf: SDF emission parsed back by Drake."""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from drake_twin.errors import ModelError
from drake_twin.twin.sdf import SDF_LINK_NAME, SdfModel, sanitize_name, write_sdf


def _cube_model(tmp_path: pathlib.Path, name: str = "cube", **overrides) -> SdfModel:
    mesh = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    path = tmp_path / "src" / "cube.obj"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True))
    m = 0.1
    I = np.eye(3) * m * (0.05**2 + 0.05**2) / 12
    kwargs = dict(name=name, visual_mesh=path, collision_meshes=[path, path], mass=m,
                  p_OCom=(0.0, 0.0, 0.025), I_Com=I, mu_static=0.6, mu_dynamic=0.5,
                  hydroelastic_modulus=1e6, dissipation=2.0, rgba=(1, 0, 0, 1), resolution_hint=0.01)
    kwargs.update(overrides)
    return SdfModel(**kwargs)


def _parse(sdf: pathlib.Path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.001)
    (instance,) = Parser(plant).AddModels(str(sdf))
    plant.Finalize()
    return plant, instance


def test_written_sdf_parses_with_the_given_physics(tmp_path):
    model = _cube_model(tmp_path)
    sdf = write_sdf(model, tmp_path / "out")
    plant, instance = _parse(sdf)
    body = plant.GetBodyByName(SDF_LINK_NAME, instance)
    # exact: the mass is written with repr(), a lossless float round trip
    assert body.default_mass() == model.mass
    spatial = body.default_spatial_inertia()
    np.testing.assert_allclose(spatial.get_com(), model.p_OCom, atol=1e-15)  # lossless round trip
    I_Bo = spatial.CalcRotationalInertia().CopyToFullMatrix3()
    # Drake stores inertia about the body origin: I_Bo = I_Com + m (|p|^2 E - p p^T)
    p = model.p_OCom
    expected = model.I_Com + model.mass * (p @ p * np.eye(3) - np.outer(p, p))
    np.testing.assert_allclose(I_Bo, expected, rtol=1e-12, atol=1e-15)  # float round trip only
    # every collision piece is a declared-convex compliant-hydroelastic mesh with friction
    root = ET.parse(sdf).getroot()
    ns = {"drake": "http://drake.mit.edu"}
    collisions = root.findall(".//collision")
    assert len(collisions) == 2
    for c in collisions:
        assert c.find(".//mesh/drake:declare_convex", ns) is not None
        props = c.find("drake:proximity_properties", ns)
        assert props.find("drake:compliant_hydroelastic", ns) is not None
        assert float(props.find("drake:hydroelastic_modulus", ns).text) == 1e6
        assert float(props.find("drake:mu_static", ns).text) == 0.6
        assert float(props.find("drake:mu_dynamic", ns).text) == 0.5
        assert float(props.find("drake:hunt_crossley_dissipation", ns).text) == 2.0
        uri = c.find(".//mesh/uri").text
        assert not pathlib.Path(uri).is_absolute() and (sdf.parent / uri).is_file()


def test_hostile_name_gives_a_valid_sdf(tmp_path):
    name = 'bad "name" <&> ü'
    sdf = write_sdf(_cube_model(tmp_path, name=name), tmp_path / "out")
    plant, instance = _parse(sdf)
    assert plant.GetModelInstanceName(instance) == sanitize_name(name) == "bad_name_ü"
    assert sdf.name == "bad_name_u.sdf"  # file names are ASCII


@pytest.mark.parametrize("name, expected", [("", "object"), ("a::b", "a_b"), ("  <>  ", "object"), ("mug-2", "mug-2")])
def test_sanitize_name(name, expected):
    assert sanitize_name(name) == expected


def test_rigid_variant_has_no_modulus(tmp_path):
    sdf = write_sdf(_cube_model(tmp_path, hydroelastic="rigid"), tmp_path / "out")
    text = sdf.read_text()
    assert "<drake:rigid_hydroelastic/>" in text and "hydroelastic_modulus" not in text
    plant, instance = _parse(sdf)
    assert plant.GetBodyByName(SDF_LINK_NAME, instance).default_mass() == 0.1


@pytest.mark.parametrize("overrides, message", [
    ({"mass": 0.0}, "mass must be positive"),
    ({"I_Com": np.diag([1e-4, 1e-4, 5e-4])}, "triangle inequality"),
    ({"I_Com": np.diag([1e-4, -1e-4, 1e-4])}, "positive definite"),
    ({"mu_static": 0.3, "mu_dynamic": 0.5}, "mu_dynamic <= mu_static"),
    ({"collision_meshes": []}, "at least one collision mesh"),
    ({"visual_mesh": pathlib.Path("/nonexistent/v.obj")}, "does not exist"),
    ({"rgba": (1, 0, 0)}, "rgba"),
    ({"hydroelastic": "soft"}, "'compliant', 'rigid'"),
])
def test_bad_model_is_a_clear_error(tmp_path, overrides, message):
    with pytest.raises(ModelError, match=message):
        _cube_model(tmp_path, **overrides)
