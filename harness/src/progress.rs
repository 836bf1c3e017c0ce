//! Progress bars (indicatif; they hide themselves when stderr is not a terminal), and the
//! bar that follows a trainer's [`Progress`] events.

use agents::nn::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// A bar with an indicatif `template` (the default bar if the template does not parse).
pub fn styled(len: usize, template: &str) -> ProgressBar {
    ProgressBar::new(len as u64).with_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// A bar over `len` items, labelled `what`.
pub fn bar(len: usize, what: &str) -> ProgressBar {
    styled(
        len,
        &format!("{what} {{bar:40}} {{pos}}/{{len}}, eta {{eta}}"),
    )
}

/// A bar over `total` episodes of which `done` are already finished.
pub fn episodes(total: usize, done: usize, label: &str) -> ProgressBar {
    let bar = styled(
        total,
        &format!("{label} {{bar:30}} {{pos}}/{{len}} episodes, {{elapsed}} elapsed, eta {{eta}}"),
    );
    bar.set_position(done as u64);
    bar.reset_eta();
    bar
}

/// A bar over a trainer's optimisation steps: each [`Progress::Begin`] starts it over with
/// the span's length, each [`Progress::Step`] moves it on.
#[derive(Debug, Clone)]
pub struct TrainingBar {
    bar: ProgressBar,
}

impl TrainingBar {
    /// A bar drawn with an indicatif `template`.
    pub fn new(template: &str) -> Self {
        TrainingBar {
            bar: styled(0, template),
        }
    }

    /// Follows one event.
    pub fn on<S, E>(&self, event: &Progress<'_, S, E>) {
        match event {
            Progress::Begin { steps } => {
                self.bar.reset();
                self.bar.set_length(*steps as u64);
            }
            Progress::Step(_) => self.bar.inc(1),
            Progress::End(_) => {}
        }
    }

    /// The indicatif bar, for its prefix and message.
    pub fn bar(&self) -> &ProgressBar {
        &self.bar
    }

    /// Prints a line on stderr above the bar (or plainly when the bar is hidden).
    pub fn println(&self, line: &str) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.suspend(|| eprintln!("{line}"));
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
