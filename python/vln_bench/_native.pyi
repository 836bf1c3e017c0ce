"""Type stubs of the native module (``vln_bench._native``); import from ``vln_bench``."""

import os
from typing import Any, Dict, List, Optional, Protocol, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str
FEATURE_DIM: int
"""Features per viewpoint, every layer: what the agents and the scorer read."""
STRUCTURE_DIM: int
"""Features of the structure block alone (what a structure-only source may return)."""
FEATURE_LAYOUT: Dict[str, Tuple[int, int]]
"""Each block of the features: ``{"structure" | "language" | "detections": (offset, length)}``."""

PathLike = Union[str, "os.PathLike[str]"]
Prediction = Dict[str, Any]

def evaluate(
    predictions: Union[PathLike, Sequence[Prediction]],
    split: Optional[PathLike] = None,
    data_dir: Optional[PathLike] = None,
    per_episode: bool = False,
    allow_missing: bool = False,
    skip_invalid: bool = False,
) -> Union[Dict[str, Any], Tuple[Dict[str, Any], List[Dict[str, Any]]]]:
    """The official R2R metrics of ``predictions``, as ``vln-bench eval --format json``.

    ``predictions`` is a leaderboard file, a run directory of ``vln-bench run`` (or its
    ``episodes.jsonl``), or a list of ``{"instr_id": "<path_id>_<k>", "trajectory":
    [[viewpoint, heading, elevation] or [viewpoint], ...]}`` dicts. ``split`` is
    ``"train"``, ``"val_seen"``, ``"val_unseen"`` (the default) or an R2R-format episode
    file. Returns the summary dict (``episodes``, ``nav_error``, ``oracle_error``,
    ``success_rate``, ``oracle_success_rate``, ``spl``, ``length``, ``ndtw``, ``sdtw``,
    ``cls``; and ``skipped`` with ``skip_invalid``), and with ``per_episode`` also one dict
    per episode (``pandas.DataFrame(rows)`` reads them). ``allow_missing`` scores a subset;
    ``skip_invalid`` scores the valid entries instead of raising ``ValueError`` listing
    every invalid one. Instructions left unscored are reported with a ``UserWarning``.
    """

class Observation:
    """What a camera at one viewpoint sees, in this project's layers."""
    @property
    def scan(self) -> str: ...
    @property
    def viewpoint(self) -> str: ...
    @property
    def semantics(self) -> npt.NDArray[np.uint8]:
        """The mpcat40 class of each pixel (0 void), shape (32, 64); equirectangular,
        world-aligned (column c: heading (c + 0.5)/64 · 2π; row r: elevation
        π/2 − (r + 0.5)/32 · π)."""
    @property
    def depth(self) -> npt.NDArray[np.float32]:
        """Distance in metres of each pixel's object (0 where void), shape (32, 64)."""
    @property
    def instances(self) -> npt.NDArray[np.uint16]:
        """The building-unique object id of each pixel (0 where void), shape (32, 64)."""
    @property
    def captions(self) -> List[str]:
        """The caption of each of the 36 views (12 · elevation index + heading index)."""
    @property
    def detections(self) -> List[List[Dict[str, Any]]]:
        """Per view, the detections: ``{"class", "box": [l, t, r, b], "confidence"}``."""
    @property
    def words(self) -> List[List[str]]:
        """Per view, the caption's words in the caption vocabulary."""
    @property
    def features(self) -> npt.NDArray[np.float32]:
        """The ``FEATURE_DIM`` features the agents read here (``FEATURE_LAYOUT``)."""
    @property
    def view_features(self) -> npt.NDArray[np.float32]:
        """The same features view by view, shape (36, 633): 41 structure numbers, 512
        caption words, 80 COCO detection confidences per view."""

class Observations:
    """Every included viewpoint's observation, from a data directory (loaded once)."""
    def __init__(self, data_dir: Optional[PathLike] = None) -> None: ...
    def at(self, scan: str, viewpoint: str) -> Observation: ...
    def scans(self) -> List[str]: ...
    def viewpoints(self, scan: str) -> List[str]: ...
    @staticmethod
    def class_names(data_dir: Optional[PathLike] = None) -> List[str]:
        """The mpcat40 class names, index 0 "void"."""

class Imagination:
    """What a world model imagined at one viewpoint, and the guidance it started from."""
    @property
    def viewpoint(self) -> str: ...
    @property
    def semantics(self) -> npt.NDArray[np.uint8]:
        """The most likely class per pixel, shape (32, 64): what the agents see."""
    @property
    def probs(self) -> npt.NDArray[np.float32]:
        """Class probabilities per pixel, shape (32, 64, 41)."""
    @property
    def depth(self) -> npt.NDArray[np.float32]:
        """Predicted depth in metres, shape (32, 64)."""
    @property
    def words(self) -> List[List[str]]:
        """The words shown to the agents of each of the 36 predicted views."""
    @property
    def word_probs(self) -> Optional[npt.NDArray[np.float32]]:
        """Per view, each caption word's predicted probability, shape (36, 512); None
        without a language stage."""
    @property
    def features(self) -> npt.NDArray[np.float32]:
        """The features the agents and the scorer see of this prediction."""
    @property
    def guidance(self) -> Dict[str, npt.NDArray[Any]]:
        """What the point cloud re-projected here: ``semantics``, ``depth``, ``mask`` and
        (when the context has captions) ``word_probs``."""

class WorldModel:
    """A world model by name over the observations of a data directory."""
    @staticmethod
    def load(
        name: str = "pathdreamer",
        models_dir: Optional[PathLike] = None,
        data_dir: Optional[PathLike] = None,
    ) -> "WorldModel":
        """``"pathdreamer"`` (both stages), the baselines ``"guidance"``, ``"nn"``,
        ``"boxes"``, the Structure Generator alone ``"sg"``, …: ``WorldModel.names()``."""
    @staticmethod
    def names() -> List[str]: ...
    @property
    def name(self) -> str: ...
    @overload
    def imagine(self, scan: str, visited: Sequence[str], target: str) -> Imagination: ...
    @overload
    def imagine(self, scan: str, visited: Sequence[str], target: Sequence[str]) -> List[Imagination]: ...
    def imagine(self, scan: str, visited: Sequence[str], target: Union[str, Sequence[str]]) -> Any:
        """What the model imagines at ``target`` from the real observations of ``visited``
        (start first); with a list, a rollout, each step built on the ones before."""

class Candidate:
    """One candidate future the planner asks a scorer about."""
    @property
    def scan(self) -> str: ...
    @property
    def viewpoints(self) -> List[str]:
        """The visited viewpoints (start first), then the candidate's moves."""
    @property
    def features(self) -> npt.NDArray[np.float32]:
        """Features at each viewpoint, shape (len, FEATURE_DIM)."""
    def __len__(self) -> int: ...

class Scorer(Protocol):
    """What ``Experiment(scorer=...)`` calls: one float per candidate, higher better."""
    def score(self, instruction: str, candidates: List[Candidate]) -> Sequence[float]: ...

class Source(Protocol):
    """What ``Experiment(source=...)`` calls for every unvisited viewpoint a candidate
    reaches: its features (``FEATURE_DIM`` or ``STRUCTURE_DIM`` numbers). An ``observe``
    with a fourth parameter also gets the candidate's unvisited viewpoints before
    ``target``."""
    def observe(self, scan: str, visited: List[str], target: str) -> npt.ArrayLike: ...

class CompatScorer:
    """The shipped compatibility ensemble as a Python scorer (the planner's own scores)."""
    def __init__(self, models_dir: Optional[PathLike] = None) -> None: ...
    def score(self, instruction: str, candidates: List[Candidate]) -> List[float]: ...

class Experiment:
    """The look-ahead planner of ``vln-bench run`` over a split."""
    def __init__(
        self,
        split: Optional[PathLike] = None,
        obs: Optional[str] = None,
        plan_steps: int = 3,
        beam: int = ...,
        follower_weight: float = ...,
        scorer: Optional[Scorer] = None,
        source: Optional[Source] = None,
        models_dir: Optional[PathLike] = None,
        data_dir: Optional[PathLike] = None,
    ) -> None: ...
    @property
    def episodes(self) -> int: ...
    def run(
        self,
        limit: Optional[int] = None,
        out: Optional[PathLike] = None,
        shard: Optional[str] = None,
    ) -> Dict[str, Any]:
        """Plans the episodes into ``out``'s journal (resumable) and returns the summary."""

class ViewPoint:
    @property
    def viewpointId(self) -> str: ...
    @property
    def ix(self) -> int: ...
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def z(self) -> float: ...
    @property
    def rel_heading(self) -> float: ...
    @property
    def rel_elevation(self) -> float: ...
    @property
    def rel_distance(self) -> float: ...

class SimState:
    @property
    def scanId(self) -> str: ...
    @property
    def step(self) -> int: ...
    @property
    def location(self) -> Optional[ViewPoint]: ...
    @property
    def heading(self) -> float: ...
    @property
    def elevation(self) -> float: ...
    @property
    def viewIndex(self) -> int: ...
    @property
    def navigableLocations(self) -> List[ViewPoint]: ...
    @property
    def rgb(self) -> npt.NDArray[np.uint8]: ...
    @property
    def depth(self) -> npt.NDArray[np.uint16]: ...
    @property
    def observation(self) -> Observation: ...
    @property
    def features(self) -> npt.NDArray[np.float32]: ...
    @property
    def view_features(self) -> npt.NDArray[np.float32]: ...

Batch = Union[Sequence[Any], npt.NDArray[Any]]

class Simulator:
    def __init__(self) -> None: ...
    def setDatasetPath(self, path: PathLike) -> None: ...
    def setNavGraphPath(self, path: PathLike) -> None: ...
    def setDataDir(self, path: PathLike) -> None: ...
    def setRenderingEnabled(self, value: bool) -> None: ...
    def setCameraResolution(self, width: int, height: int) -> None: ...
    def setCameraVFOV(self, vfov: float) -> None: ...
    def setElevationLimits(self, min: float, max: float) -> bool: ...
    def setDiscretizedViewingAngles(self, value: bool) -> None: ...
    def setRestrictedNavigation(self, value: bool) -> None: ...
    def setPreloadingEnabled(self, value: bool) -> None: ...
    def setDepthEnabled(self, value: bool) -> None: ...
    def setBatchSize(self, size: int) -> None: ...
    def setCacheSize(self, size: int) -> None: ...
    def setSeed(self, seed: int) -> None: ...
    def initialize(self) -> None: ...
    def newEpisode(self, scanIds: Batch, viewpointIds: Batch, headings: Batch, elevations: Batch) -> None: ...
    def newRandomEpisode(self, scanIds: Batch) -> None: ...
    def makeAction(self, index: Batch, heading: Batch, elevation: Batch) -> None: ...
    def getState(self) -> List[SimState]: ...
    def close(self) -> None: ...
    def resetTimers(self) -> None: ...
    def timingInfo(self) -> str: ...
