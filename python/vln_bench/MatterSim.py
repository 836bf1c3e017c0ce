"""A drop-in for Matterport3DSimulator's ``MatterSim`` Python module, rendering off.

Change one line of an agent::

    import vln_bench.MatterSim as MatterSim

and ``MatterSim.Simulator()`` gives upstream's batched navigation API — the setters,
``initialize``, ``newEpisode``, ``newRandomEpisode``, ``makeAction``, ``getState`` — with
upstream's semantics to the float (field of view, ordering of ``navigableLocations``,
heading convention, discretised views, elevation limits, the exceptions of invalid
input). Nothing is rendered: ``rgb`` and ``depth`` are zero images of the camera's size.

Beyond upstream, every state carries this project's observation of where the agent stands:
``state.observation`` (semantic panorama, captions, detections) and ``state.features``.
"""

from ._native import SimState, Simulator, ViewPoint

__all__ = ["SimState", "Simulator", "ViewPoint"]
