"""Differential check of two MatterSim implementations, state by state.

Drives two modules with the `MatterSim.Simulator` API (typically upstream's
Matterport3DSimulator build, `MatterSim`, and this project's `vln_bench.MatterSim`) with
identical calls, in one interpreter, and compares every field of every state: scanId, step,
location (viewpointId, ix, x, y, z, rel values), heading, elevation, viewIndex and
navigableLocations (the same viewpoints in the same order; ix and x, y, z exactly;
rel_heading, rel_elevation, rel_distance within --tol). What it covers:

* walks: random episodes over every scan of scans.txt, under a grid of settings (continuous
  and discretised angles, restricted navigation on and off, several camera resolutions and
  vertical fields of view, elevation limits, batch sizes), random actions (moves to a random
  navigable location, turns, elevation changes, saturating ones) and setter calls in the
  middle of episodes (resolution, VFOV, elevation limits, which take effect at once);
* newRandomEpisode with several seeds, each module in a fresh process per seed (upstream's
  graph and its random engine are a process-wide singleton);
* the exceptions (and their Python types) of bad input, and edge cases of the API.

Allowed differences are counted, not failed: reorderings of navigable locations whose sort
keys sqrt(rel_heading^2 + rel_elevation^2) tie exactly (upstream's std::sort is unstable),
and the angles of neighbours less than --near-dup metres away horizontally (ill-conditioned).
Every mismatch is printed with a minimal reproduction: the exact calls, batch 1 when the
agent's own calls reproduce it.

usage (upstream's build dir on PYTHONPATH):
    PYTHONPATH=/path/to/Matterport3DSimulator/build python benchmarks/diff_mattersim.py \\
        --module-a MatterSim --module-b vln_bench.MatterSim [--data-dir DIR] \\
        [--episodes 8] [--steps 24] [--batch 16] [--json report.json]

Exit status 0 when no mismatch (other than the allowed ones) was found, 1 otherwise.
"""
import argparse
import importlib
import json
import math
import os
import pathlib
import random
import struct
import subprocess
import sys
import tempfile
from collections import Counter

PI = math.pi
DEG15 = PI / 12
DEG30 = PI / 6


# ---------------------------------------------------------------------------------------
# The connectivity graphs, read here to pick start viewpoints and to know the near-duplicates
# ---------------------------------------------------------------------------------------


class Graphs:
    """scans.txt and each scan's included / excluded viewpoints and near-duplicate pairs."""

    def __init__(self, nav_dir, near_dup):
        self.dir = pathlib.Path(nav_dir)
        self.scans = (self.dir / "scans.txt").read_text().split()
        self.included = {}
        self.excluded = {}
        self.near = {}
        for scan in self.scans:
            data = json.loads((self.dir / f"{scan}_connectivity.json").read_text())
            ids = [v["image_id"] for v in data]
            pos = [(v["pose"][3], v["pose"][7], v["pose"][11]) for v in data]
            inc = [bool(v["included"]) for v in data]
            self.included[scan] = [i for i, ok in zip(ids, inc) if ok]
            self.excluded[scan] = [i for i, ok in zip(ids, inc) if not ok]
            pairs = set()
            for a, v in enumerate(data):
                if not inc[a]:
                    continue
                for b, u in enumerate(v["unobstructed"]):
                    if u and b != a and inc[b]:
                        dx, dy = pos[b][0] - pos[a][0], pos[b][1] - pos[a][1]
                        if math.hypot(dx, dy) < near_dup:
                            pairs.add((ids[a], ids[b]))
            self.near[scan] = pairs

    def near_pairs(self):
        return sum(len(p) for p in self.near.values())


# ---------------------------------------------------------------------------------------
# Snapshots and comparison
# ---------------------------------------------------------------------------------------


def snap_vp(v):
    return (v.viewpointId, v.ix, v.x, v.y, v.z, v.rel_heading, v.rel_elevation, v.rel_distance)


def snap_state(s):
    loc = s.location
    return {
        "scanId": s.scanId,
        "step": s.step,
        "location": None if loc is None else snap_vp(loc),
        "heading": s.heading,
        "elevation": s.elevation,
        "viewIndex": s.viewIndex,
        "nav": [snap_vp(v) for v in s.navigableLocations],
    }


def snap_all(sim):
    return [snap_state(s) for s in sim.getState()]


def _is_f32(x):
    return x == struct.unpack("f", struct.pack("f", x))[0]


def sort_key(vp):
    return math.sqrt(vp[5] * vp[5] + vp[6] * vp[6])


class Stats:
    def __init__(self):
        self.c = Counter()
        self.max_diff = Counter()  # field -> max |a - b| over compared values (not near-dups)

    def diff(self, field, a, b):
        d = abs(a - b)
        if d == 0:
            self.c[f"exact:{field}"] += 1
        if d > self.max_diff[field]:
            self.max_diff[field] = d
        return d


def _tuples(s):
    """A snapshot with tuples for viewpoints (they come back from JSON as lists)."""
    loc = s["location"]
    return dict(s, location=None if loc is None else tuple(loc), nav=[tuple(v) for v in s["nav"]])


def compare_states(sa, sb, graphs, stats, tol):
    """Problems (a list of strings) between two snapshots of one agent."""
    problems = []
    stats.c["states"] += 1
    sa, sb = _tuples(sa), _tuples(sb)
    for f in ("scanId", "step", "viewIndex"):
        if sa[f] != sb[f]:
            problems.append(f"{f}: {sa[f]!r} != {sb[f]!r}")
    for f in ("heading", "elevation"):
        a, b = sa[f], sb[f]
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
            stats.c[f"exact:{f}"] += 1
            continue
        if stats.diff(f, a, b) > 1e-9 or (math.isnan(a) != math.isnan(b)):
            problems.append(f"{f}: {a!r} != {b!r}")
    la, lb = sa["location"], sb["location"]
    if (la is None) != (lb is None):
        problems.append(f"location: {la!r} != {lb!r}")
    elif la is not None:
        if la[:2] != lb[:2]:
            problems.append(f"location id/ix: {la[:2]} != {lb[:2]}")
        for k, f in ((2, "x"), (3, "y"), (4, "z")):
            if stats.diff(f, la[k], lb[k]) != 0:
                problems.append(f"location.{f}: {la[k]!r} != {lb[k]!r}")
        if la[5:] != (0.0, 0.0, 0.0) or lb[5:] != (0.0, 0.0, 0.0):
            problems.append(f"location rel values not 0: {la[5:]} / {lb[5:]}")
    na, nb = sa["nav"], sb["nav"]
    stats.c["navigable entries"] += len(na)
    ida, idb = [v[0] for v in na], [v[0] for v in nb]
    here = la[0] if la is not None else None
    near = graphs.near.get(sa["scanId"], set())
    if ida != idb:
        if set(ida) != set(idb) or len(ida) != len(idb):
            odd = set(ida) ^ set(idb)
            if here is not None and all((here, j) in near for j in odd):
                stats.c["allowed: near-duplicate in/out of view"] += 1
            else:
                problems.append(
                    f"navigable set: only A {sorted(set(ida) - set(idb))}, "
                    f"only B {sorted(set(idb) - set(ida))}"
                )
            return problems
        # Same set, another order: allowed where the sort keys tie exactly.
        ka = {v[0]: sort_key(v) for v in na}
        kb = {v[0]: sort_key(v) for v in nb}
        exact_ties = all(ka[x] == ka[y] for x, y in zip(ida, idb))
        involves_near = any((here, x) in near for x, y in zip(ida, idb) if x != y)
        if exact_ties and ida[0] == idb[0]:
            stats.c["allowed: reorder of exact ties"] += 1
        elif involves_near:
            stats.c["allowed: reorder involving a near-duplicate"] += 1
        else:
            detail = [
                (x, ka[x], y, kb[y]) for x, y in zip(ida, idb) if x != y
            ]
            problems.append(f"navigable order (id, key in A, id, key in B): {detail}")
    by_b = {v[0]: v for v in nb}
    for k, va in enumerate(na):
        vb = by_b.get(va[0])
        if vb is None:
            continue
        if va[1] != vb[1]:
            problems.append(f"nav {va[0]} ix {va[1]} != {vb[1]}")
        for i, f in ((2, "x"), (3, "y"), (4, "z")):
            if stats.diff(f, va[i], vb[i]) != 0:
                problems.append(f"nav {va[0]}.{f}: {va[i]!r} != {vb[i]!r}")
        if stats.diff("rel_distance", va[7], vb[7]) > tol:
            problems.append(f"nav {va[0]}.rel_distance: {va[7]!r} != {vb[7]!r}")
        if k == 0:
            if va[5:] != (0.0, 0.0, 0.0) or vb[5:] != (0.0, 0.0, 0.0):
                problems.append(f"navigableLocations[0] rel values not 0: {va[5:]} / {vb[5:]}")
            continue
        if (here, va[0]) in near:
            stats.c["near-duplicate entries (angles not compared)"] += 1
            if va[5:7] != vb[5:7]:
                stats.c["near-duplicate entries whose angles differ"] += 1
            stats.diff("rel_heading of near-duplicates", va[5], vb[5])
            stats.diff("rel_elevation of near-duplicates", va[6], vb[6])
            continue
        stats.c["compared neighbour entries"] += 1
        for side, v in (("A", va), ("B", vb)):
            if _is_f32(v[5]):
                stats.c[f"{side} rel_heading values exact in float32"] += 1
        for i, f in ((5, "rel_heading"), (6, "rel_elevation")):
            if stats.diff(f, va[i], vb[i]) > tol:
                problems.append(f"nav {va[0]}.{f}: {va[i]!r} != {vb[i]!r}")
    return problems


# ---------------------------------------------------------------------------------------
# Calls, applied identically to both simulators
# ---------------------------------------------------------------------------------------


def configure(sim, cfg, nav_dir):
    """The setters of a configuration; returns setElevationLimits' answer (or None)."""
    sim.setNavGraphPath(str(nav_dir))
    sim.setRenderingEnabled(False)
    sim.setCameraResolution(*cfg["res"])
    sim.setCameraVFOV(cfg["vfov"])
    answer = None
    if cfg.get("elev") is not None:
        answer = sim.setElevationLimits(*cfg["elev"])
    sim.setDiscretizedViewingAngles(cfg["disc"])
    sim.setRestrictedNavigation(cfg["restricted"])
    sim.setBatchSize(cfg["batch"])
    if "seed" in cfg:
        sim.setSeed(cfg["seed"])
    sim.initialize()
    return answer


def as_kind(values, kind):
    """The batched argument as a list, tuple or numpy array (all must be accepted)."""
    if kind == "raw":
        return values
    if kind == "tuple":
        return tuple(values)
    if kind == "numpy":
        import numpy as np

        if all(isinstance(v, str) for v in values):
            return np.array(values)
        if all(isinstance(v, int) for v in values):
            return np.array(values, dtype=np.int64)
        return np.array(values, dtype=np.float64)
    return list(values)


def apply(sim, call):
    """Runs one recorded call; returns ('ok', result) or ('raised', type name, message)."""
    name, args, kind = call
    try:
        if name in ("newEpisode", "makeAction", "newRandomEpisode"):
            result = getattr(sim, name)(*[as_kind(a, kind) for a in args])
        else:
            result = getattr(sim, name)(*args)
        if name == "getState":
            result = [snap_state(s) for s in result]
        elif name == "timingInfo":
            result = type(result).__name__
        return ("ok", result)
    except Exception as e:  # the types are compared
        return ("raised", type(e).__name__, str(e))


def project(call, agent):
    """The call as agent `agent` alone would get it (batch 1)."""
    name, args, kind = call
    if name in ("newEpisode", "makeAction", "newRandomEpisode"):
        return (name, [[a[agent]] for a in args], kind)
    return call


def render_call(call):
    name, args, kind = call
    shown = ", ".join(repr(list(a)) if isinstance(a, (list, tuple)) else repr(a) for a in args)
    suffix = f"   # arguments passed as {kind}" if kind != "list" else ""
    return f"sim.{name}({shown}){suffix}"


def render_repro(cfg, calls, nav_dir):
    lines = [
        "sim = MatterSim.Simulator()",
        f"sim.setNavGraphPath({str(nav_dir)!r}); sim.setRenderingEnabled(False)",
        f"sim.setCameraResolution{tuple(cfg['res'])}; sim.setCameraVFOV({cfg['vfov']!r})",
    ]
    if cfg.get("elev") is not None:
        lines.append(f"sim.setElevationLimits{tuple(cfg['elev'])}")
    lines.append(
        f"sim.setDiscretizedViewingAngles({cfg['disc']}); "
        f"sim.setRestrictedNavigation({cfg['restricted']}); sim.setBatchSize({cfg['batch']})"
    )
    lines.append("sim.initialize()")
    lines += [render_call(c) for c in calls]
    lines.append("sim.getState()")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# Walks
# ---------------------------------------------------------------------------------------


def rand_heading(rng):
    r = rng.random()
    if r < 0.4:
        return rng.uniform(0, 2 * PI)
    if r < 0.6:
        return rng.uniform(-4 * PI, 4 * PI)
    if r < 0.8:  # multiples of 15 degrees: halves of the discretised step
        return rng.randrange(-30, 30) * DEG15
    return rng.choice([0.0, 2 * PI, -1e-12, 1e-12, 2 * PI - 1e-12, 1e6, -1e6, PI])


def rand_elevation(rng, cfg):
    r = rng.random()
    if r < 0.3:
        return 0.0
    if r < 0.6:
        return rng.uniform(-0.7, 0.7)
    if r < 0.8:
        return rng.uniform(-2.0, 2.0)
    lo, hi = cfg.get("elev") or (-0.94, 0.94)
    return rng.choice([DEG15, -DEG15, DEG15 + 1e-12, -DEG15 - 1e-12, DEG30, -DEG30, lo, hi,
                       PI / 2, -PI / 2])


def rand_heading_delta(rng):
    r = rng.random()
    if r < 0.35:
        return 0.0
    if r < 0.65:
        return rng.uniform(-PI, PI)
    if r < 0.85:
        return rng.choice([DEG30, -DEG30, 1.0, -1.0])
    return rng.choice([1e-9, -1e-9, 7.0, -7.0, 2 * PI, -2 * PI])


def rand_elevation_delta(rng):
    r = rng.random()
    if r < 0.5:
        return 0.0
    if r < 0.8:
        return rng.uniform(-0.4, 0.4)
    return rng.choice([DEG30, -DEG30, 2.0, -2.0, 1e-9, -1e-9])


def settings_grid(batch):
    """(disc, restricted) x five cameras; elevation limits and batch sizes cycle."""
    cameras = [
        ((320, 240), 0.8),  # the defaults
        ((640, 480), math.radians(60)),  # R2R's agents
        ((100, 100), 0.5),
        ((1280, 240), 1.2),  # hfov 6.4 rad: wider than a full turn
        ((240, 320), 0.3),  # portrait, narrow
    ]
    elevs = [None, (-0.5, 0.5), (-1.5, 1.5), (0.1, 0.5)]  # the last is refused
    batches = [batch, 1, max(2, batch // 2), 7]
    grid = []
    n = 0
    for disc in (False, True):
        for restricted in (True, False):
            for res, vfov in cameras:
                grid.append({
                    "disc": disc, "restricted": restricted, "res": res, "vfov": vfov,
                    "elev": elevs[n % len(elevs)], "batch": batches[n % len(batches)],
                })
                n += 1
    return grid


class Report:
    def __init__(self):
        self.mismatches = []
        self.notes = []

    def mismatch(self, title, repro, detail):
        self.mismatches.append({"title": title, "repro": repro, "detail": detail})
        print(f"\nMISMATCH: {title}\n  {detail}\n  reproduction:\n    "
              + repro.replace("\n", "\n    "), flush=True)

    def note(self, text):
        self.notes.append(text)
        print(f"note: {text}", flush=True)


def replay(mods, cfg, calls, nav_dir, graphs, tol):
    """Runs `calls` on fresh simulators; the problems of the last call's states (or None
    when the last call's outcomes differ in kind)."""
    sims = [m.Simulator() for m in mods]
    for s in sims:
        configure(s, cfg, nav_dir)
    outcomes = None
    for c in calls:
        outcomes = [apply(s, c) for s in sims]
    if outcomes[0][0] != outcomes[1][0] or (outcomes[0][0] == "raised" and outcomes[0][1] != outcomes[1][1]):
        return [f"outcomes {outcomes[0][:2]} != {outcomes[1][:2]}"]
    st = [snap_all(s) for s in sims]
    throwaway = Stats()
    problems = []
    for sa, sb in zip(*st):
        problems += compare_states(sa, sb, graphs, throwaway, tol)
    return problems


def minimise(mods, cfg, calls, agent, state_a, nav_dir, graphs, tol):
    """The smallest reproduction found: one newEpisode at the state's pose, or the agent's
    own calls at batch 1, or the full calls."""
    one = dict(cfg, batch=1)
    # Camera settings in force at the end of `calls`.
    cam = [c for c in calls if c[0] in ("setCameraResolution", "setCameraVFOV", "setElevationLimits")]
    if state_a["location"] is not None:
        direct = cam + [("newEpisode", [[state_a["scanId"]], [state_a["location"][0]],
                                         [state_a["heading"]], [state_a["elevation"]]], "list")]
        if replay(mods, one, direct, nav_dir, graphs, tol):
            return one, direct
    own = [project(c, agent) for c in calls]
    if replay(mods, one, own, nav_dir, graphs, tol):
        return one, own
    return cfg, calls


def walk(mods, cfg, graphs, nav_dir, rng, episodes, steps, stats, report, tol, scan_cycle):
    sims = [m.Simulator() for m in mods]
    answers = [configure(s, cfg, nav_dir) for s in sims]
    if answers[0] != answers[1]:
        report.mismatch("setElevationLimits answer", f"sim.setElevationLimits{cfg['elev']}",
                        f"{answers[0]!r} != {answers[1]!r}")
    if cfg.get("elev") is not None and answers[0] is False:
        cfg = dict(cfg, elev=None)  # refused: the defaults stay (repro without it)
    batch = cfg["batch"]
    found = 0
    for _ in range(episodes):
        scans = [next(scan_cycle) for _ in range(batch)]
        vps = [rng.choice(graphs.included[s]) for s in scans]
        calls = [("newEpisode", [scans, vps,
                                 [rand_heading(rng) for _ in scans],
                                 [rand_elevation(rng, cfg) for _ in scans]],
                  rng.choice(["list", "list", "tuple", "numpy"]))]
        for t in range(steps + 1):
            if t == 0:
                new_calls = calls[:]
            else:
                before = snap_all(sims[0])
                new_calls = []
                r = rng.random()
                if r < 0.03:
                    res = rng.choice([(320, 240), (640, 480), (50, 200), (400, 100)])
                    new_calls.append(("setCameraResolution", list(res), "list"))
                elif r < 0.06:
                    new_calls.append(("setCameraVFOV", [rng.choice([0.3, 0.8, 1.5, 2.5])], "list"))
                elif r < 0.08:
                    new_calls.append(("setElevationLimits",
                                      [rng.choice([-0.3, -1.0, -1.6, 0.2]),
                                       rng.choice([0.3, 1.0, 1.6, -0.2])], "list"))
                idx = [rng.randrange(len(s["nav"])) if rng.random() < 0.8 else 0 for s in before]
                new_calls.append(("makeAction", [idx,
                                                 [rand_heading_delta(rng) for _ in idx],
                                                 [rand_elevation_delta(rng) for _ in idx]],
                                  rng.choice(["list", "list", "tuple", "numpy"])))
                calls += new_calls
            out = None
            for c in new_calls:
                out = [apply(s, c) for s in sims]
                if out[0][0] != out[1][0] or (out[0][0] == "raised" and out[0][1] != out[1][1]) \
                        or (out[0][0] == "ok" and out[0][1] != out[1][1]):
                    report.mismatch(f"outcome of {c[0]}", render_repro(cfg, calls, nav_dir),
                                    f"A {out[0]} / B {out[1]}")
                    found += 1
            if out[0][0] == "raised":
                report.note(f"both raised {out[0][1]} in a walk: {out[0][2]}")
                break
            st = [snap_all(s) for s in sims]
            stats.c["states compared in walks"] += len(st[0])
            bad = None
            for agent, (sa, sb) in enumerate(zip(*st)):
                problems = compare_states(sa, sb, graphs, stats, tol)
                if problems and bad is None:
                    bad = (agent, sa, problems)
            if bad is not None:
                agent, sa, problems = bad
                mcfg, mcalls = minimise(mods, cfg, calls, agent, sa, nav_dir, graphs, tol)
                report.mismatch(f"state after {calls[-1][0]} (agent {agent} of {batch})",
                                render_repro(mcfg, mcalls, nav_dir), "; ".join(problems[:6]))
                found += 1
                break  # the simulators have diverged: start the next episode afresh
    return found


# ---------------------------------------------------------------------------------------
# Exceptions and edge cases (one interpreter)
# ---------------------------------------------------------------------------------------


def outcome_str(o):
    if o[0] == "raised":
        return f"{o[1]}({o[2][:90]!r})"
    return f"ok {o[1]!r}"


def edge_cases(mods, graphs, nav_dir, report, tol):
    scan = graphs.scans[0]
    vp = graphs.included[scan][0]
    vp2 = graphs.included[scan][1]
    excluded = next(((s, graphs.excluded[s][0]) for s in graphs.scans if graphs.excluded[s]), None)
    base = {"disc": False, "restricted": True, "res": (640, 480), "vfov": math.radians(60),
            "batch": 2}
    rows = []

    def case(title, setup, calls, compare_after=True):
        """Fresh simulators, `setup` ('none' | 'init' | 'episode'), then `calls`; the last
        call's outcomes and the states after it are compared."""
        sims = [m.Simulator() for m in mods]
        for s in sims:
            if setup != "none":
                configure(s, base, nav_dir)
            if setup == "episode":
                s.newEpisode([scan, scan], [vp, vp2], [0.5, 1.0], [0.0, 0.1])
        outs = None
        for c in calls:
            outs = [apply(s, c) for s in sims]
        same = outs[0][0] == outs[1][0] and outs[0][1] == outs[1][1]
        row = {"case": title, "A": outcome_str(outs[0]), "B": outcome_str(outs[1])}
        if compare_after:
            try:
                st = [snap_all(s) for s in sims]
                if len(st[0]) != len(st[1]):
                    after = f"{len(st[0])} states != {len(st[1])}"
                else:
                    ps = []
                    for sa, sb in zip(*st):
                        ps += compare_states(sa, sb, graphs, Stats(), tol)
                    after = "same" if not ps else "; ".join(ps[:3])
            except Exception as e:
                after = f"getState raised {type(e).__name__}: {e}"
            if after != "same" and outs[0][0] == "raised" and outs[1][0] == "raised":
                # Upstream changes some agents before it raises (not required of B).
                row["states after the exception"] = after
            else:
                row["states after"] = after
                same = same and after == "same"
        row["same"] = same
        rows.append(row)
        print(f"  [{'same' if same else 'DIFF'}] {title}: A {row['A']} | B {row['B']}"
              + "".join(f" | {k}: {row[k]}" for k in ("states after", "states after the exception")
                        if k in row and row[k] != "same"), flush=True)
        return sims, outs

    L = "list"
    print("\nexceptions and edge cases:")
    case("unknown scan (agent 1)", "init",
         [("newEpisode", [[scan, "nope"], [vp, vp], [0.3, 0.3], [0.0, 0.0]], L)])
    case("unknown viewpoint (agent 1)", "init",
         [("newEpisode", [[scan, scan], [vp, "nope"], [0.3, 0.3], [0.0, 0.0]], L)])
    if excluded:
        case("excluded viewpoint", "init",
             [("newEpisode", [[excluded[0]] * 2, [excluded[1]] * 2, [0.0, 0.0], [0.0, 0.0]], L)])
    case("unknown scan in newRandomEpisode", "init", [("newRandomEpisode", [[scan, "nope"]], L)])
    case("makeAction before initialize", "none", [("makeAction", [[0], [0.0], [0.0]], L)])
    case("makeAction after initialize, before newEpisode", "init",
         [("makeAction", [[0, 0], [0.0, 0.0], [0.0, 0.0]], L)])
    case("getState before initialize", "none", [("getState", [], L)])
    sims, _ = case("getState after initialize, before newEpisode", "init", [("getState", [], L)])
    case("invalid action index (agent 1, = len)", "episode",
         [("makeAction", [[0, 99], [0.1, 0.1], [0.0, 0.0]], L)])
    case("negative index", "episode", [("makeAction", [[-1, 0], [0.0, 0.0], [0.0, 0.0]], L)])
    case("float index", "episode", [("makeAction", [[0.0, 0], [0.0, 0.0], [0.0, 0.0]], L)])
    case("bool index", "episode", [("makeAction", [[True, 0], [0.0, 0.0], [0.0, 0.0]], L)])
    case("numpy int64 index", "episode", [("makeAction", [[0, 1], [0.0, 0.0], [0.0, 0.0]], "numpy")])
    case("tuple arguments", "episode", [("makeAction", [[0, 1], [0.0, 0.0], [0.0, 0.0]], "tuple")])
    for k, what in enumerate(("index", "heading", "elevation")):
        args = [[0, 0], [0.0, 0.0], [0.0, 0.0]]
        args[k] = args[k][:1]
        case(f"too few entries: makeAction {what}", "episode", [("makeAction", args, L)])
    for k, what in enumerate(("scanIds", "viewpointIds", "headings", "elevations")):
        args = [[scan, scan], [vp, vp2], [0.0, 0.0], [0.0, 0.0]]
        args[k] = args[k][:1]
        case(f"too few entries: newEpisode {what}", "init", [("newEpisode", args, L)])
    case("too few entries: newRandomEpisode", "init", [("newRandomEpisode", [[scan]], L)])
    case("more entries than the batch", "init",
         [("newEpisode", [[scan] * 3, [vp, vp2, "nope"], [0.0] * 3, [0.0] * 3], L)])
    case("a str as scanIds", "init", [("newEpisode", [scan, [vp, vp2], [0.0, 0.0], [0.0, 0.0]], "raw")])
    case("a set as index", "episode", [("makeAction", [{0}, [0.0, 0.0], [0.0, 0.0]], "raw")])
    case("a generator as headings", "episode",
         [("makeAction", [[0, 0], (x for x in (0.0, 0.0)), [0.0, 0.0]], "raw")])
    case("bytes as index", "episode", [("makeAction", [b"\x00\x00", [0.0, 0.0], [0.0, 0.0]], "raw")])
    case("NaN elevation (continuous)", "init",
         [("newEpisode", [[scan, scan], [vp, vp2], [0.0, 0.0], [float("nan"), 0.0]], L)])
    case("NaN heading (continuous)", "init",
         [("newEpisode", [[scan, scan], [vp, vp2], [float("nan"), 0.0], [0.0, 0.0]], L)])
    case("inf elevation (continuous)", "init",
         [("newEpisode", [[scan, scan], [vp, vp2], [0.0, 0.0], [float("inf"), -float("inf")]], L)])
    for lim in [(0.1, 0.5), (-0.5, -0.1), (-PI / 2, 0.5), (-0.5, PI / 2), (-1e-9, 1e-9), (0.0, 0.5)]:
        case(f"setElevationLimits{lim}", "init", [("setElevationLimits", list(lim), L)], False)
    case("setSeed(2**31)", "none", [("setSeed", [2 ** 31], L)], False)
    case("setSeed(-1)", "none", [("setSeed", [-1], L)], False)
    case("setBatchSize(-1)", "none", [("setBatchSize", [-1], L)], False)
    case("setCameraResolution(640.0, 480)", "none", [("setCameraResolution", [640.0, 480], L)], False)
    case("setCameraVFOV(1) (an int)", "none", [("setCameraVFOV", [1], L)], False)
    case("initialize twice, then newEpisode of batch entries", "init",
         [("initialize", [], L), ("newEpisode", [[scan, scan], [vp, vp2], [0.0, 0.0], [0.0, 0.0]], L)])
    case("close, initialize, newEpisode", "episode",
         [("close", [], L), ("initialize", [], L),
          ("newEpisode", [[scan, scan], [vp, vp2], [0.0, 0.0], [0.0, 0.0]], L)])
    case("close, then makeAction", "episode",
         [("close", [], L), ("makeAction", [[0, 0], [0.0, 0.0], [0.0, 0.0]], L)])
    case("timingInfo returns str", "episode", [("timingInfo", [], L)], False)

    # rgb / depth: the (zero) images, shape and dtype, before and after a resolution change.
    try:
        import numpy as np

        sims = [m.Simulator() for m in mods]
        for s in sims:
            configure(s, dict(base, res=(64, 48)), nav_dir)
            s.newEpisode([scan, scan], [vp, vp2], [0.0, 0.0], [0.0, 0.0])
        desc = []
        for s in sims:
            st = s.getState()[0]
            rgb, depth = np.asarray(st.rgb), np.asarray(st.depth)
            s.setCameraResolution(32, 16)
            s.makeAction([0, 0], [0.0, 0.0], [0.0, 0.0])
            st2 = s.getState()[0]
            rgb2 = np.asarray(st2.rgb)
            desc.append(f"rgb {rgb.shape} {rgb.dtype} zero={not rgb.any()}, depth {depth.shape} "
                        f"{depth.dtype} zero={not depth.any()}; after setCameraResolution(32, 16): "
                        f"rgb {rgb2.shape}")
        same = desc[0] == desc[1]
        rows.append({"case": "rgb/depth images", "A": desc[0], "B": desc[1], "same": same})
        print(f"  [{'same' if same else 'DIFF'}] rgb/depth images: A {desc[0]} | B {desc[1]}")
    except Exception as e:
        print(f"  rgb/depth check failed: {type(e).__name__}: {e}")
    return rows


# ---------------------------------------------------------------------------------------
# Checks in fresh processes (upstream's process-wide graph and random engine)
# ---------------------------------------------------------------------------------------


def child(spec):
    """Runs in a fresh process: the JSON of what `spec` asked."""
    mod = importlib.import_module(spec["module"])
    kind = spec["kind"]
    if kind == "random":
        sim = mod.Simulator()
        cfg = spec["cfg"]
        configure(sim, cfg, spec["nav"])
        out = []
        for scans in spec["calls"]:
            r = apply(sim, ("newRandomEpisode", [scans], "list"))
            if r[0] == "raised":
                out.append({"raised": r[1]})
                continue
            out.append(snap_all(sim))
        return out
    if kind == "two-simulators":
        out = []
        for seed in spec["seeds"]:
            sim = mod.Simulator()
            configure(sim, dict(spec["cfg"], seed=seed), spec["nav"])
            sim.newRandomEpisode(spec["scans"])
            out.append([s["location"][0] for s in snap_all(sim)])
        return out
    if kind == "bad-nav-path":
        sim = mod.Simulator()
        sim.setNavGraphPath(spec["bad"])
        sim.setRenderingEnabled(False)
        r1 = apply(sim, ("initialize", [], "list"))
        r2 = apply(sim, ("newEpisode", [[spec["scan"]], [spec["vp"]], [0.0], [0.0]], "list"))
        sim2 = mod.Simulator()  # a second simulator, good path, same process
        sim2.setNavGraphPath(spec["nav"])
        sim2.setRenderingEnabled(False)
        r3 = apply(sim2, ("newEpisode", [[spec["scan"]], [spec["vp"]], [0.0], [0.0]], "list"))
        return [outcome_str(r) for r in (r1, r2, r3)]
    if kind == "first-path-wins":
        sims = []
        for path in (spec["nav"], spec["other"]):
            sim = mod.Simulator()
            sim.setNavGraphPath(path)
            sim.setRenderingEnabled(False)
            sims.append(sim)
        outs = [apply(s, ("newEpisode", [[spec["scan"]], [spec["vp"]], [0.0], [0.0]], "list"))
                for s in sims]
        return [outcome_str(r) for r in outs]
    raise SystemExit(f"unknown child kind {kind}")


def in_child(module, spec):
    spec = dict(spec, module=module)
    p = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1:] or [f"exit {p.returncode}"]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def random_episodes(mods, names, graphs, nav_dir, report, tol):
    print("\nnewRandomEpisode (each module in a fresh process per seed):")
    rng = random.Random(5)
    scans = graphs.scans
    calls = [rng.sample(scans, 6) for _ in range(3)]
    calls.append(calls[0] + [scans[1], scans[2]])  # entries past the batch: drawn, not used
    rows = []
    n_same = n_all = 0
    for seed in (1, 0, 7, 12345, 2 ** 31 - 1, -1, -3):
        for disc in (False, True):
            cfg = {"disc": disc, "restricted": True, "res": (640, 480), "vfov": math.radians(60),
                   "batch": 6, "seed": seed}
            spec = {"kind": "random", "cfg": cfg, "nav": str(nav_dir), "calls": calls}
            res = [in_child(n, spec) for n in names]
            if any(isinstance(r, dict) for r in res):
                print(f"  seed {seed} disc {disc}: child failed {res}")
                continue
            problems = []
            for k, (ea, eb) in enumerate(zip(*res)):
                if isinstance(ea, dict) or isinstance(eb, dict):
                    if ea != eb:
                        problems.append(f"call {k}: {ea} / {eb}")
                    continue
                for agent, (sa, sb) in enumerate(zip(ea, eb)):
                    n_all += 1
                    ps = compare_states(sa, sb, graphs, Stats(), tol)
                    if ps:
                        problems.append(f"call {k} agent {agent}: {'; '.join(ps[:3])}")
                    else:
                        n_same += 1
            first = [(s["location"][0][:8], round(s["heading"], 6)) for s in res[0][0][:2]]
            ok = not problems
            print(f"  [{'same' if ok else 'DIFF'}] seed {seed:>11} disc {disc!s:5}: A starts "
                  f"{first} ..." + ("" if ok else f"  B: {[(s['location'][0][:8], round(s['heading'], 6)) for s in res[1][0][:2]]}"))
            rows.append({"seed": seed, "disc": disc, "same": ok, "problems": problems[:4]})
            if not ok:
                lines = [f"sim.setSeed({seed}); sim.setDiscretizedViewingAngles({disc}); "
                         f"sim.setBatchSize(6); sim.initialize()  # in a fresh process"]
                lines += [f"sim.newRandomEpisode({c!r})" for c in calls]
                report.mismatch(f"newRandomEpisode, seed {seed}, discretised {disc}",
                                "\n".join(lines), "; ".join(problems[:3]))
    print(f"  {n_same} of {n_all} random-episode states the same")

    # Two simulators in one process: upstream's engine is shared (the first seed wins and the
    # draws continue); compare what each module does.
    spec = {"kind": "two-simulators", "seeds": [1, 2], "nav": str(nav_dir),
            "cfg": {"disc": False, "restricted": True, "res": (640, 480), "vfov": 1.0,
                    "batch": 3}, "scans": calls[0][:3]}
    res = [in_child(n, spec) for n in names]
    ref = [in_child(names[0], dict(spec, seeds=[2])), in_child(names[1], dict(spec, seeds=[2]))]
    print(f"  two simulators in one process, seeds 1 then 2: A {res[0]} | B {res[1]}")
    print(f"  a lone simulator seeded 2:                      A {ref[0]} | B {ref[1]}")
    rows.append({"two simulators": {"A": res[0], "B": res[1], "lone seed 2": ref}})
    return rows, n_same, n_all


def process_checks(names, graphs, nav_dir):
    print("\nnavigation-graph path (each module in a fresh process):")
    scan = graphs.scans[0]
    vp = graphs.included[scan][0]
    rows = []
    spec = {"kind": "bad-nav-path", "bad": "/nonexistent/connectivity", "nav": str(nav_dir),
            "scan": scan, "vp": vp}
    res = [in_child(n, spec) for n in names]
    for label, a, b in zip(["initialize with a bad path", "newEpisode with a bad path",
                            "then a 2nd simulator, good path"], res[0], res[1]):
        print(f"  [{'same' if a == b else 'DIFF'}] {label}: A {a} | B {b}")
        rows.append({"case": label, "A": a, "B": b, "same": a == b})
    # A second directory with only some scans: does the first simulator's path win?
    with tempfile.TemporaryDirectory(prefix="diff_mattersim_nav_") as tmp:
        other = pathlib.Path(tmp)
        other_scan = graphs.scans[1]
        (other / "scans.txt").write_text(other_scan + "\n")
        (other / f"{other_scan}_connectivity.json").symlink_to(
            graphs.dir / f"{other_scan}_connectivity.json")
        spec = {"kind": "first-path-wins", "nav": str(nav_dir), "other": str(other),
                "scan": scan, "vp": vp}
        res = [in_child(n, spec) for n in names]
    for label, a, b in zip(["sim 1 (full path): newEpisode in " + scan,
                            "sim 2 (a path without that scan): newEpisode in " + scan],
                           res[0], res[1]):
        print(f"  [{'same' if a == b else 'DIFF'}] {label}: A {a} | B {b}")
        rows.append({"case": label, "A": a, "B": b, "same": a == b})
    return rows


# ---------------------------------------------------------------------------------------


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        print(json.dumps(child(json.loads(sys.argv[2]))))
        return 0
    here = pathlib.Path(__file__).resolve().parents[2]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--module-a", default="MatterSim")
    p.add_argument("--module-b", default="vln_bench.MatterSim")
    p.add_argument("--data-dir", default=os.environ.get("VLN_BENCH_DATA", here.parent / "shared" / "data"))
    p.add_argument("--episodes", type=int, default=8, help="episodes per setting of the grid")
    p.add_argument("--steps", type=int, default=24, help="makeAction calls per episode")
    p.add_argument("--batch", type=int, default=16, help="the largest batch of the grid")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tol", type=float, default=1e-4)
    p.add_argument("--near-dup", type=float, default=0.05)
    p.add_argument("--json", help="write the report here")
    args = p.parse_args()

    names = [args.module_a, args.module_b]
    mods = [importlib.import_module(n) for n in names]
    for n, m in zip(names, mods):
        print(f"{n}: {getattr(m, '__file__', '?')}")
    nav_dir = pathlib.Path(args.data_dir) / "connectivity"
    graphs = Graphs(nav_dir, args.near_dup)
    print(f"{len(graphs.scans)} scans; {graphs.near_pairs()} directed reachable pairs under "
          f"{args.near_dup} m horizontally")
    report = Report()

    # Fresh-process checks first: nothing here has loaded a graph yet.
    path_rows = process_checks(names, graphs, nav_dir)
    random_rows, rand_same, rand_all = random_episodes(mods, names, graphs, nav_dir, report, args.tol)
    edge_rows = edge_cases(mods, graphs, nav_dir, report, args.tol)

    print("\nwalks:")
    stats = Stats()
    rng = random.Random(args.seed)
    order = list(graphs.scans)
    rng.shuffle(order)

    def cycle():
        while True:
            yield from order

    scan_cycle = cycle()
    grid = settings_grid(args.batch)
    for cfg in grid:
        before = stats.c["states compared in walks"]
        n = walk(mods, cfg, graphs, nav_dir, rng, args.episodes, args.steps, stats, report,
                 args.tol, scan_cycle)
        print(f"  disc={cfg['disc']!s:5} restricted={cfg['restricted']!s:5} res={cfg['res']} "
              f"vfov={cfg['vfov']:.3f} elev={cfg['elev']} batch={cfg['batch']}: "
              f"{stats.c['states compared in walks'] - before} states, {n} mismatches", flush=True)

    print("\nsummary:")
    for k in ("allowed: reorder of exact ties", "allowed: reorder involving a near-duplicate",
              "allowed: near-duplicate in/out of view"):
        stats.c[k] += 0
    for k in sorted(stats.c):
        print(f"  {k}: {stats.c[k]}")
    for k in sorted(stats.max_diff):
        print(f"  max |A - B| {k}: {stats.max_diff[k]:.3g}")
    print(f"  newRandomEpisode states the same: {rand_same} of {rand_all}")
    diffs = [r for r in edge_rows + path_rows if not r["same"]]
    print(f"  edge cases: {len(edge_rows) + len(path_rows) - len(diffs)} the same, {len(diffs)} differ")
    for r in diffs:
        extra = f" | states after: {r['states after']}" if r.get("states after", "same") != "same" else ""
        print(f"    {r['case']}: A {r['A']} | B {r['B']}{extra}")
    partial = [r for r in edge_rows if "states after the exception" in r]
    print(f"  exceptions after which the states differ (A changed agents before raising): {len(partial)}")
    for r in partial:
        print(f"    {r['case']}: {r['states after the exception']}")
    print(f"  mismatches in walks and random episodes: {len(report.mismatches)}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({
            "modules": names, "counts": dict(stats.c),
            "max_diff": dict(stats.max_diff), "mismatches": report.mismatches,
            "edge_cases": edge_rows, "process_checks": path_rows, "random": random_rows,
        }, indent=1, default=str))
    return 1 if report.mismatches else 0


if __name__ == "__main__":
    sys.exit(main())
