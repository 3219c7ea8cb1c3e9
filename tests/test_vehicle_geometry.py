"""The vehicle's own geometry: seen in Meshcat and by contact, not by its camera."""

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from uavdiagram.config import load_scenario
from uavdiagram.vehicle import load_vehicle


def test_the_camera_does_not_render_the_vehicle_itself():
    config = load_scenario(None, ())
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(config.plant, builder)
    model, _, _ = load_vehicle(plant, config.vehicle, config.camera)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    bodies = [plant.get_body(b) for b in plant.GetBodyIndices(model)]
    visuals = [g for body in bodies for g in plant.GetVisualGeometriesForBody(body)]
    collisions = [g for body in bodies for g in plant.GetCollisionGeometriesForBody(body)]
    assert visuals and collisions
    assert all(inspector.GetPerceptionProperties(g) is None for g in visuals)
    assert all(inspector.GetIllustrationProperties(g) is not None for g in visuals)
    assert all(inspector.GetProximityProperties(g) is not None for g in collisions)
