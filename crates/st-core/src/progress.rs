//! Progress bars that stay clean beside log lines.
//!
//! Every bar made here joins one process-wide [`MultiProgress`] on stderr; a log writer that
//! writes through [`suspend`] clears the bars, prints its line and redraws them, so bars and logs
//! never tear each other. Bars draw only when stderr is a terminal and [`set_hidden`] has not
//! hidden them (the CLI's `-q`).

use std::sync::OnceLock;

pub use indicatif::ProgressBar;
use indicatif::{MultiProgress, ProgressDrawTarget, ProgressStyle};

fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// Hides (or shows again) every bar of the process.
pub fn set_hidden(hidden: bool) {
    bars().set_draw_target(if hidden {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    });
}

/// A bar over `len` items of `unit` (a spinner with a count when `len` is unknown), or a hidden
/// one when `show` is false.
#[must_use]
pub fn bar(len: Option<u64>, unit: &str, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let (bar, template) = match len {
        Some(n) => (
            ProgressBar::new(n),
            format!(
                "{{bar:30}} {{pos}}/{{len}} {unit}  {{msg}}  [{{elapsed_precise}}<{{eta_precise}}]"
            ),
        ),
        None => (
            ProgressBar::new_spinner(),
            format!("{{spinner}} {{pos}} {unit}  {{msg}}  [{{elapsed_precise}}]"),
        ),
    };
    bar.set_style(
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bars().add(bar)
}

/// Runs `f` (which writes to stderr) with every bar cleared, then redraws them.
pub fn suspend<R>(f: impl FnOnce() -> R) -> R {
    bars().suspend(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_count_and_hidden_bars_stay_hidden() {
        let b = bar(Some(3), "episodes", true);
        b.inc(2);
        assert_eq!((b.position(), b.length()), (2, Some(3)));
        let s = bar(None, "records", true);
        s.inc(5);
        assert_eq!((s.position(), s.length()), (5, None));
        assert!(bar(Some(3), "x", false).is_hidden());
        assert_eq!(suspend(|| 7), 7);
    }
}
