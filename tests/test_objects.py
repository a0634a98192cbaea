"""drake_twin.objects: the generated library, parsed and simulated in Drake."""

from __future__ import annotations

import os
import pathlib

import numpy as np
import pytest

from drake_twin.errors import DrakeTwinError, ScenarioError
from drake_twin.objects import get_object, library_object_sdf, list_objects, load_library
from drake_twin.twin.sdf import SDF_LINK_NAME

PROCEDURAL = sorted(n for n, s in load_library().items() if s.shape.kind != "ycb")
TASK_OBJECTS = {"banana", "lemon", "white_cup", "white_box", "yellow_cube", "green_cube", "blue_can", "basket",
                "cutlery_box", "support_box_a", "support_box_b", "wooden_box", "blue_cup"}


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory):
    """Procedural objects are generated into a fresh cache (a few seconds), so the
    tests exercise generation, not a stale cache."""
    old = os.environ.get("DRAKE_TWIN_CACHE")
    os.environ["DRAKE_TWIN_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        del os.environ["DRAKE_TWIN_CACHE"]
    else:
        os.environ["DRAKE_TWIN_CACHE"] = old


def _parse(sdf: pathlib.Path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.001)
    (instance,) = Parser(plant).AddModels(str(sdf))
    plant.Finalize()
    return plant, instance


def test_library_holds_the_nine_tasks_objects():
    assert TASK_OBJECTS <= set(list_objects())


@pytest.mark.parametrize("name", PROCEDURAL)
def test_object_parses_in_drake_with_true_mass_and_valid_inertia(name, tmp_path):
    obj = get_object(name)
    plant, instance = _parse(library_object_sdf(obj, tmp_path))
    body = plant.GetBodyByName(SDF_LINK_NAME, instance)
    assert body.default_mass() == load_library()[name].mass  # exact: written losslessly
    spatial = body.default_spatial_inertia()
    assert spatial.IsPhysicallyValid()
    moments = np.linalg.eigvalsh(obj.I_Com)
    # relative slack 1e-9 covers float rounding of thin-shell inertias; anything
    # non-physical violates these by orders of magnitude more
    assert moments[0] > 0 and moments[2] <= (moments[0] + moments[1]) * (1 + 1e-9)
    np.testing.assert_allclose(spatial.get_com(), obj.p_OCom, atol=1e-15)  # lossless round trip
    # frame convention: bounding box bottom-face centre at the origin (float noise only)
    lo, hi = obj.vertices_O().min(axis=0), obj.vertices_O().max(axis=0)
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(hi - lo, obj.size, atol=1e-12)


def test_unknown_object_error_lists_valid_names():
    with pytest.raises(ScenarioError, match=r"unknown object 'unicorn'.*'yellow_cube'"):
        get_object("unicorn")
    assert issubclass(ScenarioError, DrakeTwinError)
