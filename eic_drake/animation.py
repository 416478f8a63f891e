"""``--animate``: a self-contained HTML replay of a run (Drake's Meshcat recording, docs/robots.md#animate).

The logged plant positions are replayed on a visual diagram of the same robot file
(``MultibodyPlant`` + ``SceneGraph`` + ``MeshcatVisualizer``), recorded as a Meshcat
animation and written with ``Meshcat.StaticHtml()``: one HTML file with the scene and the
JavaScript inlined, which opens offline. The Meshcat server this needs listens on
127.0.0.1 only, lives for the duration of :func:`write_animation` and is closed before it
returns. Runs without ``--animate`` never create a Meshcat.
"""

import dataclasses
from pathlib import Path

import numpy as np

#: Frames per second of the replay.
FPS = 30.0


@dataclasses.dataclass
class Animation:
    """What :func:`write_animation` wrote.

    Attributes
    ----------
    path : pathlib.Path
        The HTML file.
    port : int
        Port of the (closed) Meshcat server on 127.0.0.1.
    frames : int
        Frames recorded.
    """

    path: Path
    port: int
    frames: int


def _record(result, meshcat, fps: float) -> tuple:
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from .robot_description import robot_weld
    from .robots import add_robot

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_robot(plant, result.scenario.robot, robot_weld(result.scenario))
    plant.Finalize()
    vis_params = MeshcatVisualizerParams()
    vis_params.role = Role.kIllustration
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, vis_params)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    t = np.asarray(result.arrays["t"])
    q = np.asarray(result.arrays["q"])
    frames = np.arange(0.0, float(t[-1]) + 1e-9, 1.0 / fps) if len(t) else np.zeros(0)
    visualizer.StartRecording(False)
    for time in frames:
        k = min(int(np.searchsorted(t, time)), len(t) - 1)
        context.SetTime(float(time))
        plant.SetPositions(plant_context, q[k])
        diagram.ForcedPublish(context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    return meshcat.StaticHtml(), len(frames)


def write_animation(result, path, fps: float = FPS) -> Animation:
    """Write ``path`` (HTML): the run's plant positions replayed with the robot's visuals.

    Parameters
    ----------
    result : RunResult
        The run (its ``scenario.robot``, weld and ``arrays["q"]``, ``arrays["t"]``).
    path : str or pathlib.Path
        Output HTML file.
    fps : float
        Replay frames per second.

    Returns
    -------
    Animation
    """
    import gc

    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = "127.0.0.1"
    meshcat = Meshcat(params)
    port = meshcat.port()
    try:
        html, frames = _record(result, meshcat, fps)
    finally:
        del meshcat  # the last reference: Meshcat stops its server
        gc.collect()
    out = Path(path)
    out.write_text(html)
    return Animation(out, port, frames)
