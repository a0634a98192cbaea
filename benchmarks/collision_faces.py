"""Hydroelastic rollout cost of a full convex hull against the simplified one.

Drops a torus' convex hull (compliant hydroelastic, modulus 1e6 Pa) 2 cm onto a
rigid hydroelastic table and simulates 1.5 s of discrete SAP at h = 5 ms, once
with the full hull and once with :func:`drake_twin.twin.simplified_hull` at 250
faces. Prints the wall time of each rollout (median of ``--repeats``) and the
resting heights, which should agree to about a millimetre.

    python benchmarks/collision_faces.py [--repeats 3] [--max-faces 250]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import tempfile
import time

import numpy as np
import trimesh
from pydrake.geometry import AddCompliantHydroelasticProperties, AddRigidHydroelasticProperties, Box, Convex, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_twin.twin import simplified_hull


def _rollout(obj_path: pathlib.Path, *, time_step: float = 0.005, duration: float = 1.5) -> tuple[float, float]:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap",
                                                      contact_model="hydroelastic_with_fallback"), builder)
    friction = CoulombFriction(0.5, 0.4)
    table = ProximityProperties()
    AddRigidHydroelasticProperties(0.01, table)
    table.AddProperty("material", "coulomb_friction", friction)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]), Box(1, 1, 0.1), "table", table)
    body = plant.AddRigidBody("torus", SpatialInertia(0.1, np.zeros(3), UnitInertia.SolidBox(0.2, 0.2, 0.04)))
    props = ProximityProperties()
    AddCompliantHydroelasticProperties(0.01, 1e6, props)
    props.AddProperty("material", "coulomb_friction", friction)
    props.AddProperty("material", "hunt_crossley_dissipation", 2.0)
    plant.RegisterCollisionGeometry(body, RigidTransform(), Convex(str(obj_path)), "hull", props)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetFreeBodyPose(context, body, RigidTransform([0, 0, 0.02 + 0.02]))
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    return wall, float(plant.EvalBodyPoseInWorld(context, body).translation()[2])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--max-faces", type=int, default=250)
    args = parser.parse_args()
    torus = trimesh.creation.torus(0.08, 0.02, major_sections=64, minor_sections=42)
    hulls = {"full": torus.convex_hull, "simplified": simplified_hull(torus, max_faces=args.max_faces)}
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for name, hull in hulls.items():
            path = pathlib.Path(tmp) / f"{name}.obj"
            path.write_text(trimesh.exchange.obj.export_obj(hull, include_normals=True))
            runs = [_rollout(path) for _ in range(args.repeats)]
            results[name] = (statistics.median(r[0] for r in runs), runs[-1][1], len(hull.faces))
            print(f"{name:>10}: {results[name][2]:5d} faces, rollout {results[name][0]:.3f} s (median of "
                  f"{args.repeats}), rest height {results[name][1] * 1000:.2f} mm")
    print(f"speed-up: {results['full'][0] / results['simplified'][0]:.1f}x; volume kept "
          f"{hulls['simplified'].volume / hulls['full'].volume:.3f}")


if __name__ == "__main__":
    main()
