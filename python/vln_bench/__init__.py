"""vln-bench from Python: R2R evaluation, a MatterSim-compatible simulator, the world model
and the look-ahead planner with Python plug points.

The work is done by the same Rust libraries the ``vln-bench`` command line runs, with the
GIL released; every error is a Python exception (``ValueError``, ``FileNotFoundError``, …)
carrying the command line's one-line message.

- :func:`evaluate` — the official R2R metrics of predictions (``vln-bench eval``).
- :mod:`vln_bench.MatterSim` — a drop-in for Matterport3DSimulator's ``MatterSim`` module
  with rendering off: ``import vln_bench.MatterSim as MatterSim``.
- :class:`Observations` — every viewpoint's semantic panorama, captions, detections and
  features.
- :class:`WorldModel` — what the world model imagines at an unvisited viewpoint.
- :class:`Experiment` — the planner of ``vln-bench run``, with a Python ``scorer`` or
  ``source``; :class:`CompatScorer` is the shipped compatibility model as such a scorer.

The data directory is ``data_dir=``, else ``$VLN_BENCH_DATA``, else ``./data``, else the
per-user cache (filled on first use); the models directory ``models_dir=``, else
``$VLN_BENCH_MODELS``, else the ``models/`` of the checkout the package was built from.
"""

from ._native import (
    FEATURE_DIM,
    FEATURE_LAYOUT,
    STRUCTURE_DIM,
    Candidate,
    CompatScorer,
    Experiment,
    Imagination,
    Observation,
    Observations,
    WorldModel,
    __version__,
    evaluate,
)
from . import MatterSim

__all__ = [
    "FEATURE_DIM",
    "FEATURE_LAYOUT",
    "STRUCTURE_DIM",
    "Candidate",
    "CompatScorer",
    "Experiment",
    "Imagination",
    "MatterSim",
    "Observation",
    "Observations",
    "WorldModel",
    "__version__",
    "evaluate",
]
