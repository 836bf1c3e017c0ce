//! Training plumbing without tensors: the learning-rate schedule and the progress events
//! that every trainer reports, so that one progress display serves them all.

/// A learning rate that rises linearly over `warmup` steps to `peak`, then falls along a
/// half cosine to `floor` at step `steps` and stays there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CosineSchedule {
    /// The rate at the end of the warm-up.
    pub peak: f64,
    /// The rate at the end of the decay.
    pub floor: f64,
    /// Steps of linear warm-up (0: none).
    pub warmup: usize,
    /// Steps until the decay ends, warm-up included.
    pub steps: usize,
}

impl CosineSchedule {
    /// The rate of optimisation step `step` (from 0).
    pub fn at(&self, step: usize) -> f64 {
        if step < self.warmup {
            return self.peak * (step + 1) as f64 / self.warmup as f64;
        }
        let t = (step - self.warmup) as f64 / self.steps.saturating_sub(self.warmup).max(1) as f64;
        self.floor
            + (self.peak - self.floor) * 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos())
    }
}

/// What a trainer reports as it goes: a span of optimisation steps (an epoch, a phase)
/// begins, each step, and the span's end, with the trainer's own record of a step (`S`)
/// and of a span (`E`).
#[derive(Debug)]
pub enum Progress<'a, S, E> {
    /// A span of `steps` optimisation steps begins.
    Begin {
        /// Steps in the span.
        steps: usize,
    },
    /// An optimisation step is done.
    Step(&'a S),
    /// The span is done.
    End(&'a E),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_warms_up_and_decays_to_its_floor() {
        let s = CosineSchedule {
            peak: 1.0,
            floor: 0.1,
            warmup: 10,
            steps: 100,
        };
        assert!(s.at(0) < 0.2);
        assert!((s.at(10) - 1.0).abs() < 1e-9);
        assert!((s.at(55) - 0.55).abs() < 1e-9);
        assert!((s.at(100) - 0.1).abs() < 1e-9);
        assert!((s.at(1000) - 0.1).abs() < 1e-9);
        let flat = CosineSchedule { warmup: 0, ..s };
        assert!((flat.at(0) - 1.0).abs() < 1e-9);
    }
}
