"""The VTK renderer set-up shared by every diagram that renders colour images
(planning scenes' outcome camera, the world's cameras): the same background and
lights, so the VLM judge sees simulated outcomes lit like the observations."""

from __future__ import annotations

__all__ = ["add_vtk_renderer"]

BACKGROUND_RGB = (0.92, 0.92, 0.92)


def add_vtk_renderer(scene_graph, name: str) -> None:
    """Add a headless RenderEngineVtk called ``name`` to ``scene_graph``: a camera
    headlight plus a ceiling light from above-front, so a table seen at a low
    elevation (the base camera's 25 degrees) is not dark."""
    from pydrake.geometry import LightParameter, MakeRenderEngineVtk, RenderEngineVtkParams

    params = RenderEngineVtkParams()
    params.default_clear_color = list(BACKGROUND_RGB)
    params.lights = [
        LightParameter(type="directional", frame="camera", intensity=0.5, direction=[0, 0, 1]),
        LightParameter(type="directional", frame="world", intensity=0.8, direction=[-0.3, 0.2, -1.0]),
    ]
    scene_graph.AddRenderer(name, MakeRenderEngineVtk(params))
