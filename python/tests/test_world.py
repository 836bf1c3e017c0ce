"""vln_bench.WorldModel: what the planner's world-model sources see, by name."""

import numpy as np
import pytest

import vln_bench
from conftest import Graph, load_split


@pytest.fixture(scope="module")
def episode(data):
    path = load_split(data, "val_unseen")[0]
    return path["scan"], path["path"]


def test_pathdreamer_imagines_both_stages_along_a_path(data, episode):
    scan, path = episode
    wm = vln_bench.WorldModel.load("pathdreamer", data_dir=data)
    one = wm.imagine(scan, path[:1], path[1])
    assert one.viewpoint == path[1]
    assert one.semantics.shape == (32, 64) and one.semantics.dtype == np.uint8
    assert one.probs.shape == (32, 64, 41)
    assert np.allclose(one.probs.sum(axis=2), 1.0, atol=1e-4)
    assert np.array_equal(one.semantics, one.probs.argmax(axis=2))
    assert one.depth.shape == (32, 64)
    assert len(one.words) == 36 and any(one.words)
    assert one.word_probs.shape == (36, 512)
    assert one.features.shape == (vln_bench.FEATURE_DIM,)
    g = one.guidance
    assert g["mask"].dtype == np.bool_ and g["mask"].any()
    assert g["semantics"].shape == (32, 64)
    rollout = wm.imagine(scan, path[:1], path[1:4])
    assert [r.viewpoint for r in rollout] == path[1:4]
    # The first step of a rollout is the one-step prediction, to the bit.
    assert np.array_equal(rollout[0].probs, one.probs)
    # Later steps build on the earlier predictions: more of the target is guided.
    assert rollout[1].guidance["mask"].sum() > 0


def test_the_baselines_load_by_name(data, episode):
    scan, path = episode
    names = vln_bench.WorldModel.names()
    assert {"guidance", "nn", "boxes", "sg", "pathdreamer"} <= set(names)
    guidance = vln_bench.WorldModel.load("guidance", data_dir=data).imagine(scan, path[:2], path[2])
    # Guidance only: the guided pixels are the prediction, the rest void.
    mask = guidance.guidance["mask"]
    assert np.array_equal(guidance.semantics[mask], guidance.guidance["semantics"][mask])
    assert (guidance.semantics[~mask] == 0).all()
    assert guidance.word_probs is None or guidance.word_probs.shape == (36, 512)


def test_bad_requests_are_one_line_exceptions(data, episode):
    scan, path = episode
    with pytest.raises(ValueError, match="unknown world model"):
        vln_bench.WorldModel.load("dreamer", data_dir=data)
    with pytest.raises(FileNotFoundError):
        vln_bench.WorldModel.load("pathdreamer", models_dir="/nonexistent", data_dir=data)
    wm = vln_bench.WorldModel.load("nn", data_dir=data)
    with pytest.raises(ValueError, match="not an included viewpoint"):
        wm.imagine(scan, path[:1], "0123456789abcdef0123456789abcdef")
    with pytest.raises(ValueError, match="unknown scan"):
        wm.imagine("nosuchscan", path[:1], path[1])
    with pytest.raises(ValueError):
        wm.imagine(scan, [], path[1])
