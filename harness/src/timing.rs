//! Wall-clock timing of a command's phases, printed with `--timing`.

use std::time::Instant;

/// Prints how long each phase took, on stderr, when enabled.
pub struct Timer {
    enabled: bool,
    start: Instant,
    last: Instant,
}

impl Timer {
    /// A timer that prints only when `enabled`.
    pub fn new(enabled: bool) -> Self {
        let now = Instant::now();
        Timer {
            enabled,
            start: now,
            last: now,
        }
    }

    /// Ends a phase named `what`.
    pub fn phase(&mut self, what: &str) {
        let now = Instant::now();
        if self.enabled {
            eprintln!(
                "timing: {what}: {:.3} s",
                now.duration_since(self.last).as_secs_f64()
            );
        }
        self.last = now;
    }

    /// Prints `line` as it is (what a phase found out about itself).
    pub fn note(&self, line: &str) {
        if self.enabled {
            eprintln!("timing: {line}");
        }
    }

    /// Prints the total.
    pub fn total(&self) {
        if self.enabled {
            eprintln!("timing: total: {:.3} s", self.start.elapsed().as_secs_f64());
        }
    }
}
