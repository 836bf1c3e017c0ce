//! Where a planning cell's time goes, for `--timing`: the follower's beam search, the
//! observations of unvisited viewpoints, and the compatibility scoring, each summed over
//! the episodes.
//!
//! Why wrappers around the plug points instead of timers inside them: a new proposer,
//! scorer or observation source is timed without knowing it is, and the planner's loop
//! stays as it reads. The clock only adds; it never changes what is computed.
//!
//! The times are wall times on the calling thread. With more than one thread, a call that
//! waits on rayon (the scorer's members, the world model's batches) may run another
//! episode's work meanwhile, which then counts twice; `RAYON_NUM_THREADS=1` gives the exact
//! split.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use agents::{AgentError, Candidate, EpisodeState, Observe, Proposer};
use anyhow::Result;
use compat_model::{CompatError, Scorer, TextEmbedding, TrajectoryInput};
use r2r::{NavGraph, Node};

use super::sources::{Imagined, ObservationSource, Visited};

/// The phases the clock tells apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum Phase {
    /// A whole episode.
    Episode = 0,
    /// The follower proposing candidates (the observations it asks for included).
    Propose,
    /// An observation source imagining one viewpoint (hits of the memo included).
    Imagine,
    /// The compatibility model scoring the candidates.
    Score,
}

thread_local! {
    /// Per phase, how many timed calls of it the thread is inside.
    static DEPTH: std::cell::Cell<[u32; 4]> = const { std::cell::Cell::new([0; 4]) };
}

/// Nanoseconds per [`Phase`], summed over the outermost calls on every thread.
#[derive(Debug, Default)]
pub struct PhaseClock {
    nanos: [AtomicU64; 4],
    episodes: AtomicU64,
}

impl PhaseClock {
    fn slot(&self, phase: Phase) -> &AtomicU64 {
        &self.nanos[phase as usize]
    }

    /// Runs `f`, adding its wall time to `phase` unless the thread is already inside that
    /// phase: an observation that asks for its prefix's (a source's `earlier`) is timed
    /// once, as one stretch of imagining.
    pub fn time<T>(&self, phase: Phase, f: impl FnOnce() -> T) -> T {
        let outermost = DEPTH.with(|d| {
            let mut depth = d.get();
            depth[phase as usize] = depth[phase as usize].saturating_add(1);
            d.set(depth);
            depth[phase as usize] == 1
        });
        let start = Instant::now();
        let out = f();
        let ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        DEPTH.with(|d| {
            let mut depth = d.get();
            depth[phase as usize] = depth[phase as usize].saturating_sub(1);
            d.set(depth);
        });
        if outermost {
            self.slot(phase).fetch_add(ns, Ordering::Relaxed);
            if phase == Phase::Episode {
                self.episodes.fetch_add(1, Ordering::Relaxed);
            }
        }
        out
    }

    /// Seconds spent in `phase` so far.
    pub fn seconds(&self, phase: Phase) -> f64 {
        self.slot(phase).load(Ordering::Relaxed) as f64 * 1e-9
    }

    /// One line: the episodes' summed time and each phase's share of it.
    pub fn report(&self) -> String {
        let total = self.seconds(Phase::Episode);
        let part = |p: Phase, note: &str| {
            let s = self.seconds(p);
            let share = if total > 0.0 { 100.0 * s / total } else { 0.0 };
            format!("{s:.1} s ({share:.0}%{note})")
        };
        format!(
            "planning {} episodes took {total:.1} s summed over them; inside it, the follower's beam search {}, imagining observations {}, compatibility scoring {}",
            self.episodes.load(Ordering::Relaxed),
            part(Phase::Propose, ", the observations it asks for included"),
            part(Phase::Imagine, ""),
            part(Phase::Score, ""),
        )
    }
}

/// A plug point whose calls are timed on a [`PhaseClock`].
pub struct Timed<'a, T: ?Sized> {
    inner: &'a T,
    clock: &'a PhaseClock,
}

impl<'a, T: ?Sized> Timed<'a, T> {
    /// `inner`, its calls added to `clock`.
    pub fn new(inner: &'a T, clock: &'a PhaseClock) -> Self {
        Timed { inner, clock }
    }
}

impl ObservationSource for Timed<'_, dyn ObservationSource + '_> {
    fn imagine(
        &self,
        visited: &Visited<'_>,
        imagined: &[Node],
        earlier: &dyn Fn(usize) -> Result<Imagined>,
    ) -> Result<Imagined> {
        self.clock.time(Phase::Imagine, || {
            self.inner.imagine(visited, imagined, earlier)
        })
    }
}

impl Proposer for Timed<'_, dyn Proposer + '_> {
    fn propose(
        &self,
        state: &EpisodeState<'_>,
        observe: &Observe<'_>,
        horizon: usize,
        beam: usize,
    ) -> Result<Vec<Candidate>, AgentError> {
        self.clock.time(Phase::Propose, || {
            self.inner.propose(state, observe, horizon, beam)
        })
    }
}

impl Scorer for Timed<'_, dyn Scorer + '_> {
    fn embed_instruction(&self, tokens: &[u32]) -> Result<TextEmbedding, CompatError> {
        self.clock
            .time(Phase::Score, || self.inner.embed_instruction(tokens))
    }

    fn embed_text(&self, text: &str, tokens: &[u32]) -> Result<TextEmbedding, CompatError> {
        self.clock
            .time(Phase::Score, || self.inner.embed_text(text, tokens))
    }

    fn score(
        &self,
        text: &TextEmbedding,
        graph: &NavGraph,
        trajectories: &[TrajectoryInput<'_>],
    ) -> Result<Vec<f32>, CompatError> {
        self.clock
            .time(Phase::Score, || self.inner.score(text, graph, trajectories))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_adds_each_phase_apart_and_counts_episodes() {
        let clock = PhaseClock::default();
        let sleep = || std::thread::sleep(std::time::Duration::from_millis(5));
        assert_eq!(clock.time(Phase::Score, || 7), 7);
        clock.time(Phase::Episode, || clock.time(Phase::Imagine, sleep));
        assert!(clock.seconds(Phase::Imagine) >= 0.005);
        // A call inside a call of the same phase is not counted again.
        let once = PhaseClock::default();
        once.time(Phase::Episode, || once.time(Phase::Episode, || ()));
        assert!(
            once.report().starts_with("planning 1 episodes"),
            "{}",
            once.report()
        );
        once.time(Phase::Episode, || ());
        assert!(
            once.report().starts_with("planning 2 episodes"),
            "{}",
            once.report()
        );
        assert!(clock.seconds(Phase::Episode) >= clock.seconds(Phase::Imagine));
        assert_eq!(clock.seconds(Phase::Propose), 0.0);
        let line = clock.report();
        assert!(line.starts_with("planning 1 episodes took"), "{line}");
        assert!(
            line.contains("beam search 0.0 s (0%, the observations"),
            "{line}"
        );
    }
}
