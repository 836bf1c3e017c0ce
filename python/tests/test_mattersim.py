"""vln_bench.MatterSim against upstream Matterport3DSimulator's `[Actions]` test cases
(src/test/main.cpp), re-expressed with the same constants, and a candidate-building loop
of the kind agents run.

Upstream's cases never clear the vector of action indices (and the last case not even the
heading and elevation changes), so `makeAction` reads only the entries of t = 0: index 0,
"stay". Each case runs that way, as upstream does, and again "moving", where agent i really
takes action t % len(navigableLocations)."""

import json
import math
import random
import struct

import pytest

import vln_bench.MatterSim as MatterSim
from conftest import Graph

HEADING = [10, 350, 350, 1, 90, 180, 90, 270, 90, 270]
HEADING_CHG = [-20, -360, 371, 89, 90, -90, -180, -180, -180, 0]
DISCRETE_HEADING = [0, 330, 300, 330, 0, 30, 0, 330, 300, 270]
ELEVATION = [10, 10, -26, -40, -40, -40, 50, 50, 40, 0]
ELEVATION_CHG = [0, -36, -30, -10, 0, 90, 5, -10, -40, 0]
DISCRETE_ELEVATION = [0, 0, -30, -30, -30, -30, 0, 30, 0, -30]
VIEW_INDEX = [12, 23, 10, 11, 0, 1, 12, 35, 22, 9]

SCANS = ["2t7WUuJeko7", "17DRP5sb8fy"]
VIEWPOINTS = ["cc34e9176bfe47ebb23c58c165203134", "5b9b2794954e4694a45fc424a8643081"]


def f32(x):
    """x rounded to single precision, as upstream reads poses."""
    return struct.unpack("f", struct.pack("f", x))[0]


def rad(d):
    return d * math.pi / 180.0


def approx(a, b, eps=1.1920929e-07 * 100, scale=1.0):
    """Catch's Approx: |a - b| < eps * (scale + max(|a|, |b|))."""
    return abs(a - b) < eps * (scale + max(abs(a), abs(b)))


def sim_for(data, discrete=False, limits=(-40, 50)):
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(data / "connectivity"))
    sim.setCameraResolution(200, 100)
    sim.setCameraVFOV(rad(45))
    sim.setRenderingEnabled(False)
    sim.setBatchSize(len(SCANS))
    if discrete:
        sim.setDiscretizedViewingAngles(True)
    assert sim.setElevationLimits(rad(limits[0]), rad(limits[1]))
    sim.initialize()
    sim.newEpisode(SCANS, VIEWPOINTS, [rad(HEADING[0])] * 2, [rad(ELEVATION[0])] * 2)
    return sim


@pytest.mark.parametrize("moving", [False, True])
@pytest.mark.parametrize("discrete", [False, True], ids=["continuous", "discrete"])
def test_motion(data, discrete, moving):
    """Upstream's "Continuous Motion" and "Discrete Motion" (elevation limits that the
    discretised case must disregard)."""
    sim = sim_for(data, discrete=discrete, limits=(-10, 10) if discrete else (-40, 50))
    headings_want = DISCRETE_HEADING if discrete else HEADING
    elevations_want = DISCRETE_ELEVATION if discrete else ELEVATION
    stale = []
    expected = list(VIEWPOINTS)
    for t in range(10):
        headings, elevations, ix = [], [], []
        for i, state in enumerate(sim.getState()):
            assert state.scanId == SCANS[i]
            assert state.step == t
            assert approx(state.heading, rad(headings_want[t]))
            assert approx(state.elevation, rad(elevations_want[t]))
            assert state.rgb.shape == (100, 200, 3)
            assert state.location.viewpointId == expected[i]
            assert state.viewIndex == (VIEW_INDEX[t] if discrete else 0)
            actions = state.navigableLocations
            stale.append(t % len(actions))
            ix.append(t % len(actions))
            if moving:
                expected[i] = actions[ix[-1]].viewpointId
            headings.append(rad(HEADING_CHG[t]))
            elevations.append(rad(ELEVATION_CHG[t]))
        sim.makeAction(ix if moving else stale, headings, elevations)
    sim.close()


@pytest.mark.parametrize("moving", [False, True])
def test_robot_relative_coords(data, moving):
    sim = sim_for(data)
    stale = []
    checked = 0
    for t in range(10):
        headings, elevations, ix = [], [], []
        for state in sim.getState():
            cur = state.location
            assert cur.rel_heading == 0 and cur.rel_elevation == 0 and cur.rel_distance == 0
            last = 0.0
            actions = state.navigableLocations
            assert actions[0].viewpointId == cur.viewpointId
            for loc in actions[1:]:
                angle = math.sqrt(loc.rel_heading ** 2 + loc.rel_elevation ** 2)
                assert angle >= last
                last = angle
                h = state.heading + loc.rel_heading
                e = state.elevation + loc.rel_elevation
                target = (
                    cur.x + math.sin(h) * math.cos(e) * loc.rel_distance,
                    cur.y + math.cos(h) * math.cos(e) * loc.rel_distance,
                    cur.z + math.sin(e) * loc.rel_distance,
                )
                # upstream compares in single precision (cv::Point3f)
                assert approx(loc.x, target[0]) and approx(loc.y, target[1]) and approx(loc.z, target[2])
                checked += 1
            stale.append(t % len(actions))
            ix.append(t % len(actions))
            headings.append(rad(HEADING_CHG[t]))
            elevations.append(rad(ELEVATION_CHG[t]))
        sim.makeAction(ix if moving else stale, headings, elevations)
    assert checked > 0
    sim.close()


def scans_of(data):
    return (data / "connectivity" / "scans.txt").read_text().split()


@pytest.mark.parametrize("moving", [False, True])
def test_navigable_locations_in_every_scan(data, moving):
    scans = scans_of(data)
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(data / "connectivity"))
    sim.setCameraResolution(20, 20)
    sim.setCameraVFOV(rad(90))
    half_hfov = math.pi / 4
    sim.setRenderingEnabled(False)
    sim.setSeed(1)
    sim.setBatchSize(len(scans))
    sim.initialize()
    sim.newRandomEpisode(scans)
    graphs = [json.loads((data / "connectivity" / f"{s}_connectivity.json").read_text()) for s in scans]
    ix, headings, elevations = [], [], []
    for t in range(10):
        moves = []
        for k, state in enumerate(sim.getState()):
            root = graphs[k]
            assert state.scanId == scans[k]
            assert state.step == t
            locs = {v.viewpointId: v for v in state.navigableLocations}
            current = next(v for v in root if v["image_id"] == state.location.viewpointId)
            assert current["included"]
            x, y, z = (f32(current["pose"][i]) for i in (3, 7, 11))
            count = 0
            for i, target in enumerate(root):
                tid = target["image_id"]
                tx, ty, tz = (f32(target["pose"][i]) for i in (3, 7, 11))
                if tid == current["image_id"]:
                    assert tid in locs
                    count += 1
                elif not current["unobstructed"][i] or not target["included"]:
                    assert tid not in locs
                else:
                    vh = f32(math.pi / 2 - math.atan2(f32(ty - y), f32(tx - x)))
                    if vh < 0:
                        vh += 2 * math.pi
                    h = state.heading
                    visible = (
                        abs(h - vh) <= half_hfov
                        or abs(h + 2 * math.pi - vh) <= half_hfov
                        or abs(h - (vh + 2 * math.pi)) <= half_hfov
                    )
                    if visible:
                        assert tid in locs, (scans[k], tid, h, vh)
                        v = locs[tid]
                        assert approx(v.x, tx) and approx(v.y, ty) and approx(v.z, tz)
                        count += 1
                    else:
                        assert tid not in locs, (scans[k], tid, h, vh)
            assert count == len(state.navigableLocations)
            moves.append(t % len(state.navigableLocations))
            if t == 0:
                ix.append(moves[-1])
                headings.append(rad(HEADING_CHG[t]))
                elevations.append(rad(ELEVATION_CHG[t]))
        if moving:
            sim.makeAction(moves, [rad(HEADING_CHG[t])] * len(scans), [rad(ELEVATION_CHG[t])] * len(scans))
        else:
            sim.makeAction(ix, headings, elevations)
    sim.close()


def test_a_candidate_loop_over_the_36_views_finds_every_neighbour(data):
    """What agents do to build their action candidates: look in each of the 36 views and
    collect navigableLocations[1:]. It must find exactly the viewpoints the graph lets the
    agent reach: unobstructed from it and included."""
    scans = scans_of(data)
    graphs = {s: json.loads((data / "connectivity" / f"{s}_connectivity.json").read_text()) for s in scans}
    rng = random.Random(500)
    picks = []
    while len(picks) < 500:
        s = rng.choice(scans)
        items = graphs[s]
        i = rng.randrange(len(items))
        if items[i]["included"]:
            picks.append((s, i))
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(data / "connectivity"))
    sim.setRenderingEnabled(False)
    sim.setDiscretizedViewingAngles(True)
    sim.setCameraResolution(640, 480)
    sim.setCameraVFOV(math.radians(60))
    sim.setBatchSize(1)
    sim.initialize()
    for s, i in picks:
        items = graphs[s]
        vp = items[i]["image_id"]
        want = {
            items[j]["image_id"]
            for j, u in enumerate(items[i]["unobstructed"])
            if u and items[j]["included"] and j != i
        }
        found = set()
        for view in range(36):
            if view == 0:
                sim.newEpisode([s], [vp], [0.0], [math.radians(-30)])
            elif view % 12 == 0:
                sim.makeAction([0], [1.0], [1.0])
            else:
                sim.makeAction([0], [1.0], [0.0])
            state = sim.getState()[0]
            assert state.viewIndex == view
            found.update(v.viewpointId for v in state.navigableLocations[1:])
        assert found == want, (s, vp)


def test_bad_input_raises_what_upstream_raises(data):
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(data / "connectivity"))
    sim.setBatchSize(2)
    with pytest.raises(RuntimeError):
        sim.makeAction([0, 0], [0, 0], [0, 0])
    with pytest.raises(IndexError):
        sim.newEpisode(["nosuchscan", SCANS[1]], VIEWPOINTS, [0, 0], [0, 0])
    with pytest.raises(ValueError, match="viewpointId"):
        sim.newEpisode(SCANS, [VIEWPOINTS[0], "nope"], [0, 0], [0, 0])
    with pytest.raises(IndexError):
        sim.newEpisode(SCANS, VIEWPOINTS, [0], [0, 0])
    with pytest.raises(TypeError):
        sim.newEpisode("2t7WUuJeko7", VIEWPOINTS, [0, 0], [0, 0])
    sim.newEpisode(SCANS + ["ignored"], VIEWPOINTS + ["ignored"], (0, 0, 0), (0.0, 0.0, 0.0))
    n = len(sim.getState()[1].navigableLocations)
    with pytest.raises(ValueError, match="Invalid action index"):
        sim.makeAction([0, n], [0, 0], [0, 0])
    with pytest.raises(TypeError):
        sim.makeAction([0, -1], [0, 0], [0, 0])
    assert [s.step for s in sim.getState()] == [0, 0]
    assert not sim.setElevationLimits(0.1, 0.5)
    np = pytest.importorskip("numpy")
    sim.makeAction(np.array([0, 0]), np.zeros(2), np.zeros(2, dtype=np.float32))
    # A graph directory that does not exist: initialize succeeds, the first episode fails,
    # with upstream's ValueError naming the file.
    lost = MatterSim.Simulator()
    lost.setNavGraphPath("/nonexistent/connectivity")
    lost.initialize()
    with pytest.raises(ValueError, match="/nonexistent/connectivity/scans.txt"):
        lost.newEpisode(SCANS[:1], VIEWPOINTS[:1], [0], [0])
    assert [s.step for s in sim.getState()] == [1, 1]


def test_states_carry_the_observation_where_they_stand(data):
    np = pytest.importorskip("numpy")
    import vln_bench

    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(data / "connectivity"))
    sim.setDataDir(str(data))
    sim.newEpisode([SCANS[0]], [VIEWPOINTS[0]], [0.0], [0.0])
    state = sim.getState()[0]
    obs = state.observation
    assert obs.semantics.shape == (32, 64) and obs.semantics.dtype == np.uint8
    assert obs.depth.shape == (32, 64)
    assert len(obs.captions) == 36 and all(isinstance(c, str) for c in obs.captions)
    assert len(obs.detections) == 36
    f = state.features
    assert f.shape == (vln_bench.FEATURE_DIM,) and f.dtype == np.float32
    views = state.view_features
    assert views.shape == (36, 633)
    lay = vln_bench.FEATURE_LAYOUT
    for block, (offset, width) in [("structure", (0, 41)), ("language", (41, 512)), ("detections", (553, 80))]:
        start, length = lay[block]
        per_view = f[start:start + length].reshape(36, -1)
        assert np.array_equal(views[:, offset:offset + width], per_view)
    again = vln_bench.Observations(data).at(SCANS[0], VIEWPOINTS[0])
    assert np.array_equal(again.features, f)
    assert np.array_equal(again.semantics, obs.semantics)
