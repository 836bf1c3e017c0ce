from . import MatterSim as MatterSim
from ._native import (
    FEATURE_DIM as FEATURE_DIM,
    FEATURE_LAYOUT as FEATURE_LAYOUT,
    STRUCTURE_DIM as STRUCTURE_DIM,
    Candidate as Candidate,
    CompatScorer as CompatScorer,
    Experiment as Experiment,
    Imagination as Imagination,
    Observation as Observation,
    Observations as Observations,
    WorldModel as WorldModel,
    __version__ as __version__,
    evaluate as evaluate,
)
