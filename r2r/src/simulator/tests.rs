//! The simulator on the synthetic world: a 4x3 grid of viewpoints 2 m apart (`synthA`, with
//! one excluded viewpoint) and a corridor (`synthB`). The upstream test cases on the real
//! graphs are in the Python package's tests.

use super::*;

struct World {
    _dir: tempfile::TempDir,
    graphs: PathBuf,
}

fn world() -> World {
    let dir = tempfile::tempdir().unwrap();
    crate::synthetic::write(dir.path(), 3).unwrap();
    let graphs = dir.path().join("connectivity");
    World { _dir: dir, graphs }
}

fn sim(w: &World, batch: usize) -> Simulator {
    let mut s = Simulator::new();
    s.configure(|c| {
        c.nav_graph_path = w.graphs.clone();
        c.batch = batch;
        c.rendering = false;
    });
    s
}

/// The first included viewpoint of `scan` and the graph.
fn first(s: &mut Simulator, scan: &str) -> (Arc<SimScan>, String) {
    let g = s.graphs().unwrap().scan(scan).unwrap();
    let ix = (0..g.len() as u32).find(|&i| g.is_included(i)).unwrap();
    let id = g.viewpoint(ix).to_string();
    (g, id)
}

#[test]
fn headings_wrap_and_elevations_clamp() {
    let w = world();
    let mut s = sim(&w, 1);
    s.initialize().unwrap();
    let (_, vp) = first(&mut s, "synthA");
    s.new_episode(&["synthA"], &[&vp], &[-0.5], &[2.0]).unwrap();
    let st = &s.states()[0];
    assert!((st.heading - (TAU - 0.5)).abs() < 1e-12);
    assert_eq!(st.elevation, 0.94);
    assert_eq!(st.view_index, 0);
    s.make_action(&[0], &[7.0], &[-5.0]).unwrap();
    let st = &s.states()[0];
    assert!((st.heading - (TAU - 0.5 + 7.0) % TAU).abs() < 1e-12);
    assert_eq!(st.elevation, -0.94);
    assert_eq!(st.step, 1);
    // Limits outside (-pi/2, 0) x (0, pi/2) are refused and change nothing.
    assert!(!s.set_elevation_limits(-2.0, 0.5));
    assert!(!s.set_elevation_limits(0.1, 0.5));
    assert!(s.set_elevation_limits(-0.2, 0.3));
    s.make_action(&[0], &[0.0], &[-1.0]).unwrap();
    assert_eq!(s.states()[0].elevation, -0.2);
}

#[test]
fn discretised_views_snap_and_move_by_sign() {
    let w = world();
    let mut s = sim(&w, 1);
    s.configure(|c| c.discretized = true);
    s.initialize().unwrap();
    let (_, vp) = first(&mut s, "synthA");
    // 45 degrees is a half step: lround takes it away from zero, to 60 degrees.
    let deg = |d: f64| d.to_radians();
    s.new_episode(&["synthA"], &[&vp], &[deg(45.0)], &[deg(15.0)])
        .unwrap();
    let st = &s.states()[0];
    assert!((st.heading - deg(60.0)).abs() < 1e-12);
    assert_eq!(st.elevation, 0.0);
    assert_eq!(st.view_index, 14);
    // 359 degrees rounds to step 12, which is 0.
    s.new_episode(&["synthA"], &[&vp], &[deg(359.0)], &[deg(-16.0)])
        .unwrap();
    let st = &s.states()[0];
    assert_eq!(st.heading, 0.0);
    assert_eq!(st.elevation, -ELEVATION_STEP);
    assert_eq!(st.view_index, 0);
    // Only the sign of a delta counts.
    s.make_action(&[0], &[0.001], &[100.0]).unwrap();
    let st = &s.states()[0];
    assert!((st.heading - deg(30.0)).abs() < 1e-12);
    assert_eq!(st.elevation, 0.0);
    assert_eq!(st.view_index, 13);
    s.make_action(&[0], &[-3.0], &[1.0]).unwrap();
    assert_eq!(s.states()[0].view_index, 24);
}

#[test]
fn navigable_locations_are_the_reachable_ones_in_view_sorted_by_angle() {
    let w = world();
    let mut s = sim(&w, 1);
    s.configure(|c| c.restricted = false);
    s.initialize().unwrap();
    let g = s.graphs().unwrap().scan("synthA").unwrap();
    for ix in (0..g.len() as u32).filter(|&i| g.is_included(i)) {
        let vp = g.viewpoint(ix).to_string();
        s.new_episode(&["synthA"], &[&vp], &[0.3], &[0.1]).unwrap();
        let st = &s.states()[0];
        assert_eq!(st.navigable[0], Location::here(ix));
        let mut listed: Vec<u32> = st.navigable[1..].iter().map(|l| l.ix).collect();
        listed.sort_unstable();
        assert_eq!(
            listed,
            g.reachable(ix),
            "all reachable ones without restriction"
        );
        for w in st.navigable[1..].windows(2) {
            assert!(w[0].angle() <= w[1].angle());
        }
        // The relative values give back the position.
        let here = g.position(ix);
        for l in &st.navigable[1..] {
            let (h, e) = (st.heading + l.rel_heading, st.elevation + l.rel_elevation);
            let p = g.position(l.ix);
            let back = [
                f64::from(here[0]) + l.rel_distance * h.sin() * e.cos(),
                f64::from(here[1]) + l.rel_distance * h.cos() * e.cos(),
                f64::from(here[2]) + l.rel_distance * e.sin(),
            ];
            for k in 0..3 {
                assert!((back[k] - f64::from(p[k])).abs() < 1e-5, "{back:?} {p:?}");
            }
            assert!(l.rel_heading.abs() <= PI);
        }
    }
    // Restricted to a 90 degree horizontal field of view: a subset, each within 45 degrees.
    let mut r = sim(&w, 1);
    r.set_camera_resolution(100, 100);
    r.set_camera_vfov(FRAC_PI_2);
    for ix in (0..g.len() as u32).filter(|&i| g.is_included(i)) {
        let vp = g.viewpoint(ix).to_string();
        r.new_episode(&["synthA"], &[&vp], &[1.0], &[0.0]).unwrap();
        for l in &r.states()[0].navigable[1..] {
            assert!(l.rel_heading.abs() <= FRAC_PI_2 / 2.0 + 1e-6, "{l:?}");
        }
    }
}

#[test]
fn bad_input_is_refused_by_name() {
    let w = world();
    let mut s = sim(&w, 2);
    assert!(matches!(
        s.make_action(&[0, 0], &[0.0, 0.0], &[0.0, 0.0]),
        Err(SimError::NotInitialized)
    ));
    let (g, vp) = first(&mut sim(&w, 1), "synthA");
    let two = [vp.as_str(), vp.as_str()];
    assert!(matches!(
        s.new_episode(&["nowhere", "synthA"], &two, &[0.0; 2], &[0.0; 2]),
        Err(SimError::UnknownScan(_))
    ));
    assert!(matches!(
        s.new_episode(
            &["synthA", "synthA"],
            &[vp.as_str(), "nope"],
            &[0.0; 2],
            &[0.0; 2]
        ),
        Err(SimError::UnknownViewpoint { .. })
    ));
    let excluded = (0..g.len() as u32).find(|&i| !g.is_included(i)).unwrap();
    let ex = g.viewpoint(excluded).to_string();
    assert!(matches!(
        s.new_episode(&["synthA"; 2], &[vp.as_str(), &ex], &[0.0; 2], &[0.0; 2]),
        Err(SimError::ExcludedViewpoint { .. })
    ));
    assert!(matches!(
        s.new_episode(&["synthA"; 2], &two, &[0.0], &[0.0; 2]),
        Err(SimError::TooFewEntries {
            what: "headings",
            ..
        })
    ));
    // Extra entries are ignored.
    s.new_episode(&["synthA"; 3], &[vp.as_str(); 3], &[0.0; 3], &[0.0; 3])
        .unwrap();
    let n = s.states()[1].navigable.len() as u64;
    let e = s.make_action(&[0, n], &[0.0; 2], &[0.0; 2]).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("MatterSim: Invalid action index: {n} in environment 1 of 2")
    );
    // No agent moved.
    assert!(s.states().iter().all(|st| st.step == 0));
}

#[test]
fn moving_follows_the_navigable_location_and_zeroes_its_relative_values() {
    let w = world();
    let mut s = sim(&w, 1);
    s.configure(|c| c.restricted = false);
    let (g, vp) = first(&mut sim(&w, 1), "synthB");
    s.new_episode(&["synthB"], &[&vp], &[0.0], &[0.0]).unwrap();
    let target = s.states()[0].navigable[1];
    s.make_action(&[1], &[0.0], &[0.0]).unwrap();
    let st = &s.states()[0];
    assert_eq!(st.location, Some(Location::here(target.ix)));
    assert_eq!(st.navigable[0], Location::here(target.ix));
    assert_eq!(st.scan_id(), g.id());
}

#[test]
fn random_episodes_repeat_for_a_seed() {
    let w = world();
    let run = |seed: i64| {
        let mut s = sim(&w, 3);
        s.configure(|c| c.seed = seed);
        s.new_random_episode(&["synthA", "synthB", "synthA"])
            .unwrap();
        s.new_random_episode(&["synthA", "synthB", "synthA"])
            .unwrap();
        s.states()
            .iter()
            .map(|st| (st.location.unwrap().ix, st.heading, st.elevation))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(5), run(5));
    let a = run(1);
    // Agent 0's heading is upstream's 0.826476 whatever the seed.
    assert!((a[0].1 - 0.826476).abs() < 1e-6);
    assert_eq!(a[0].1, run(9)[0].1);
    assert!(a.iter().all(|x| x.2 == 0.0));
}
