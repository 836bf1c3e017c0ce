//! Decoding tests on the synthetic world with freshly initialised networks.

use std::collections::BTreeSet;
use std::sync::Mutex;

use r2r::{Node, Split};

use super::net::Params;
use super::*;
use crate::test_world::{blank, World};
use crate::train::LabeledEpisode;

fn all_episodes(w: &World) -> Vec<LabeledEpisode<'_>> {
    let mut eps = w.episodes(Split::Train);
    eps.extend(w.episodes(Split::ValUnseen));
    eps
}

fn state<'a>(e: &'a LabeledEpisode<'a>, visited: &'a [Node]) -> EpisodeState<'a> {
    EpisodeState {
        graph: e.graph,
        instruction: &e.tokens,
        start_heading: e.heading,
        visited,
    }
}

#[test]
fn beam_of_width_one_is_greedy_decoding() {
    let w = World::get();
    for seed in 0..4 {
        let f = w.follower(seed);
        for e in all_episodes(w) {
            let obs = w.observe(e.graph);
            let greedy = f.greedy(&e.start(), &obs).unwrap();
            let start = [greedy[0]];
            let cands = f
                .beam_search(&state(&e, &start), &obs, f.config().max_steps, 1)
                .unwrap();
            assert_eq!(cands.len(), 1);
            let mut beam = vec![greedy[0]];
            beam.extend(&cands[0].steps);
            assert_eq!(beam, greedy, "seed {seed} episode {}", e.instr_id);
            assert_eq!(cands[0].stops, greedy.len() <= f.config().max_steps);
        }
    }
}

#[test]
fn batched_greedy_decoding_equals_one_at_a_time() {
    let w = World::get();
    let f = w.follower(11);
    let eps = all_episodes(w);
    let starts: Vec<EpisodeStart<'_>> = eps.iter().map(LabeledEpisode::start).collect();
    let batched = f
        .greedy_all(
            &starts,
            &|i, p| w.features(eps[i].graph, *p.last().unwrap()),
            5,
        )
        .unwrap();
    for (e, b) in eps.iter().zip(&batched) {
        assert_eq!(&f.greedy(&e.start(), &w.observe(e.graph)).unwrap(), b);
        assert!(b.windows(2).all(|p| e.graph.is_adjacent(p[0], p[1])));
        assert!(b.len() <= f.config().max_steps + 1);
    }
}

#[test]
fn replaying_a_greedy_prefix_continues_the_greedy_walk() {
    let w = World::get();
    let f = w.follower(3);
    let mut checked = 0;
    for e in all_episodes(w) {
        let obs = w.observe(e.graph);
        let greedy = f.greedy(&e.start(), &obs).unwrap();
        for k in 1..greedy.len() {
            let cands = f
                .beam_search(&state(&e, &greedy[..=k]), &obs, f.config().max_steps, 1)
                .unwrap();
            let rest = &cands[0].steps;
            let n = rest.len().min(greedy.len() - k - 1);
            assert_eq!(&rest[..n], &greedy[k + 1..k + 1 + n], "{}", e.instr_id);
            checked += 1;
        }
    }
    assert!(checked > 0, "some greedy walk should move");
}

#[test]
fn proposals_respect_beam_and_horizon_and_always_offer_stop_now() {
    let w = World::get();
    let f = w.follower(5);
    for e in all_episodes(w).iter().take(6) {
        let obs = w.observe(e.graph);
        let start = [e.gold[0]];
        for (horizon, beam) in [(0, 3), (1, 1), (1, 4), (2, 3), (3, 5), (4, 2)] {
            let cands = f.propose(&state(e, &start), &obs, horizon, beam).unwrap();
            assert!(!cands.is_empty() && cands.len() <= beam);
            assert!(cands.iter().any(|c| c.steps.is_empty() && c.stops));
            for c in &cands {
                assert!(c.steps.len() <= horizon);
                assert!(c.stops || c.steps.len() == horizon, "{c:?}");
                assert!(c.log_prob <= 0.0 && c.log_prob.is_finite());
                let mut walk = vec![start[0]];
                walk.extend(&c.steps);
                assert!(walk.windows(2).all(|p| e.graph.is_adjacent(p[0], p[1])));
            }
            assert!(cands.windows(2).all(|p| p[0].log_prob >= p[1].log_prob));
        }
    }
}

#[test]
fn an_unpruned_search_covers_every_future_exactly_once() {
    let w = World::get();
    let f = w.follower(8);
    let e = &w.episodes(Split::Train)[0];
    let obs = w.observe(e.graph);
    let start = [e.gold[0]];
    for horizon in 0..=3 {
        let cands = f
            .beam_search(&state(e, &start), &obs, horizon, 100_000)
            .unwrap();
        // Stop at a depth below the horizon, or be cut there: the probabilities of all
        // futures sum to one. With no move allowed there is only "stop now".
        let total: f64 = cands.iter().map(|c| c.log_prob.exp()).sum();
        if horizon == 0 {
            assert_eq!(cands.len(), 1);
            assert!(cands[0].steps.is_empty() && cands[0].stops && total < 1.0);
        } else {
            assert!((total - 1.0).abs() < 1e-4, "horizon {horizon}: {total}");
        }
        let distinct: BTreeSet<(Vec<Node>, bool)> =
            cands.iter().map(|c| (c.steps.clone(), c.stops)).collect();
        assert_eq!(distinct.len(), cands.len());
    }
}

#[test]
fn every_observation_goes_through_the_callback_along_candidate_paths() {
    let w = World::get();
    let f = w.follower(2);
    let e = &w.episodes(Split::Train)[1];
    let g = e.graph;
    let gold = &e.gold;
    let visited = &gold[..2.min(gold.len())];
    let asked: Mutex<Vec<Vec<Node>>> = Mutex::new(Vec::new());
    let observe = |path: &[Node]| {
        asked.lock().unwrap().push(path.to_vec());
        blank()
    };
    let horizon = 2;
    let cands = f
        .beam_search(&state(e, visited), &observe, horizon, 100_000)
        .unwrap();
    let asked = asked.into_inner().unwrap();
    // What must have been observed: every visited prefix, and every candidate prefix at
    // which the agent decided (all but the end of a cut candidate).
    let mut expected: BTreeSet<Vec<Node>> =
        (1..=visited.len()).map(|k| visited[..k].to_vec()).collect();
    for c in &cands {
        let decided = if c.stops {
            c.steps.len()
        } else {
            c.steps.len() - 1
        };
        for k in 0..=decided {
            let mut p = visited.to_vec();
            p.extend(&c.steps[..k]);
            expected.insert(p);
        }
    }
    let asked_set: BTreeSet<Vec<Node>> = asked.iter().cloned().collect();
    assert_eq!(asked_set.len(), asked.len(), "each path is observed once");
    assert_eq!(asked_set, expected);
    for p in &asked {
        assert!(p.starts_with(visited) || visited.starts_with(p));
        assert!(p.windows(2).all(|s| g.is_adjacent(s[0], s[1])));
    }
}

#[test]
fn what_the_callback_returns_is_what_the_agent_sees() {
    let w = World::get();
    let f = w.follower(4);
    let e = &w.episodes(Split::Train)[2];
    let start = [e.gold[0]];
    let gt = f
        .beam_search(&state(e, &start), &w.observe(e.graph), 2, 50)
        .unwrap();
    let bl = f
        .beam_search(&state(e, &start), &|_: &[Node]| blank(), 2, 50)
        .unwrap();
    let lp = |c: &[Candidate]| c.iter().map(|c| c.log_prob).collect::<Vec<_>>();
    assert_ne!(lp(&gt), lp(&bl));
}

#[test]
fn bad_states_and_observations_are_errors() {
    let w = World::get();
    let f = w.follower(1);
    let e = &w.episodes(Split::Train)[0];
    let g = e.graph;
    let obs = w.observe(g);
    let start = e.gold[0];
    let far = (0..g.len() as Node)
        .find(|&n| n != start && !g.is_adjacent(start, n))
        .unwrap();
    let err = f.propose(&state(e, &[start, far]), &obs, 2, 3).unwrap_err();
    assert!(matches!(err, AgentError::State(_)), "{err}");
    assert!(f.propose(&state(e, &[]), &obs, 2, 3).is_err());
    assert!(f
        .propose(&state(e, &[g.len() as Node]), &obs, 2, 3)
        .is_err());
    let short = |_: &[Node]| Features::from(vec![0.0f32; 7]);
    let err = f.propose(&state(e, &[start]), &short, 2, 3).unwrap_err();
    assert!(matches!(err, AgentError::Observation { .. }), "{err}");
    assert!(err.to_string().contains(g.id(start)), "{err}");
}

#[test]
fn checkpoints_round_trip_and_bad_ones_name_the_file() {
    let w = World::get();
    let cfg = w.config();
    let params = Params::init(cfg, 9).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("f.safetensors");
    params.save(&file).unwrap();
    let json = CheckpointConfig::new(cfg, serde_json::Value::Null).unwrap();
    std::fs::write(
        file.with_extension("json"),
        serde_json::to_string(&json).unwrap(),
    )
    .unwrap();
    let (back, _) = Follower::load(&file, Some(cfg.vocab_size)).unwrap();
    let a = Follower::new(params).unwrap();
    for e in all_episodes(w) {
        let obs = w.observe(e.graph);
        assert_eq!(
            a.greedy(&e.start(), &obs).unwrap(),
            back.greedy(&e.start(), &obs).unwrap()
        );
    }
    // Truncated weights.
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let err = Follower::load(&file, None).unwrap_err().to_string();
    assert!(
        err.contains("f.safetensors") && !err.contains('\n'),
        "{err}"
    );
    // Weights of another architecture.
    let other = super::net::NetConfig {
        hidden_dim: 24,
        ..cfg
    };
    Params::init(other, 1).unwrap().save(&file).unwrap();
    let err = Follower::load(&file, None).unwrap_err().to_string();
    assert!(
        err.contains("f.safetensors") && err.contains("architecture"),
        "{err}"
    );
    // A tokenizer of another size, a missing configuration.
    let err = Follower::load(&file, Some(cfg.vocab_size + 1))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("f.json") && err.contains("vocabulary"),
        "{err}"
    );
    // Settings edited after training, and a record without their checksum.
    let mut edited: serde_json::Value = serde_json::to_value(&json).unwrap();
    edited["net"]["max_tokens"] = serde_json::Value::from(3);
    std::fs::write(file.with_extension("json"), edited.to_string()).unwrap();
    let err = Follower::load(&file, None).unwrap_err().to_string();
    assert!(
        err.contains("f.json") && err.contains("net_sha256"),
        "{err}"
    );
    edited.as_object_mut().unwrap().remove("net_sha256");
    std::fs::write(file.with_extension("json"), edited.to_string()).unwrap();
    let err = Follower::load(&file, None).unwrap_err().to_string();
    assert!(err.contains("no net_sha256"), "{err}");
    std::fs::remove_file(file.with_extension("json")).unwrap();
    let err = Follower::load(&file, None).unwrap_err().to_string();
    assert!(err.contains("f.json"), "{err}");
}
