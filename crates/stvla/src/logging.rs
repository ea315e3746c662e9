//! The binary's log output: the `tracing` events of every crate, and what dependencies (rapier,
//! parry, tokenizers, ...) log through `log`, on stderr, written around the progress bars.

use std::io::{IsTerminal, Write};

use tracing_subscriber::fmt::MakeWriter;
use tracing_subscriber::EnvFilter;

/// The project's crates, whose `info` events are shown by default.
const OURS: [&str; 10] = [
    "stvla",
    "st_core",
    "st_data",
    "st_eval",
    "st_model",
    "st_policy",
    "st_serve",
    "st_sim",
    "st_traces",
    "st_train",
];

/// The filter of `-v` (count) and `-q`: by default our crates at `info` and dependencies at
/// `warn`; `-v` adds our `debug` and dependencies' `info`, `-vv` everything at `trace`; `-q`
/// only warnings and errors.
fn directives(verbose: u8, quiet: bool) -> String {
    let (ours, deps) = match (quiet, verbose) {
        (true, _) => ("warn", "warn"),
        (false, 0) => ("info", "warn"),
        (false, 1) => ("debug", "info"),
        (false, _) => ("trace", "trace"),
    };
    let mut d = deps.to_string();
    for c in OURS {
        d += &format!(",{c}={ours}");
    }
    d
}

/// Stderr, with the progress bars cleared around each line.
#[derive(Clone, Copy)]
struct BarAwareStderr;

impl Write for BarAwareStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        st_core::progress::suspend(|| std::io::stderr().write_all(buf))?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// The subscriber for a filter, writing to `writer`.
fn subscriber<W>(
    filter: EnvFilter,
    ansi: bool,
    targets: bool,
    writer: W,
) -> impl tracing::Subscriber
where
    W: for<'a> MakeWriter<'a> + Send + Sync + 'static,
{
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_target(targets)
        .without_time()
        .with_writer(writer)
        .finish()
}

/// Installs the process's subscriber (and the `log` bridge): `RUST_LOG` when set, else the
/// level of `-v`/`-q`; `-q` also hides the progress bars.
pub(crate) fn init(verbose: u8, quiet: bool) {
    let filter = match std::env::var("RUST_LOG") {
        Ok(s) if !s.trim().is_empty() => EnvFilter::new(s),
        _ => EnvFilter::new(directives(verbose, quiet)),
    };
    st_core::progress::set_hidden(quiet);
    let ansi = std::io::stderr().is_terminal();
    let sub = subscriber(filter, ansi, verbose > 0, || BarAwareStderr);
    // A second subscriber (none here) is the only failure; logging is not worth failing a run.
    let _ = tracing::subscriber::set_global_default(sub);
    let _ = tracing_log::LogTracer::init();
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;

    #[derive(Clone, Default)]
    struct Buffer(Arc<Mutex<Vec<u8>>>);

    impl Write for Buffer {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// What `emit` logs under the filter of `verbose`/`quiet`.
    fn captured(verbose: u8, quiet: bool, emit: impl FnOnce()) -> String {
        let buf = Buffer::default();
        let out = buf.clone();
        let sub = subscriber(
            EnvFilter::new(directives(verbose, quiet)),
            false,
            false,
            move || out.clone(),
        );
        tracing::subscriber::with_default(sub, emit);
        let bytes = buf.0.lock().unwrap().clone();
        String::from_utf8(bytes).unwrap()
    }

    #[test]
    fn levels_follow_verbose_and_quiet_and_log_records_are_bridged() {
        // Dependencies' `log` records reach the subscriber through the bridge.
        tracing_log::LogTracer::init().unwrap();
        let emit = || {
            tracing::info!(target: "st_eval", "ours at info");
            tracing::debug!(target: "st_eval", "ours at debug");
            log::info!(target: "rapier3d", "a dependency at info");
            log::warn!(target: "rapier3d", "a dependency's warning");
        };
        let default = captured(0, false, emit);
        assert!(default.contains("ours at info"), "{default}");
        assert!(!default.contains("ours at debug"), "{default}");
        assert!(!default.contains("a dependency at info"), "{default}");
        assert!(default.contains("a dependency's warning"), "{default}");
        let verbose = captured(1, false, emit);
        assert!(verbose.contains("ours at debug") && verbose.contains("a dependency at info"));
        let quiet = captured(0, true, emit);
        assert!(!quiet.contains("ours at info"), "{quiet}");
        assert!(quiet.contains("a dependency's warning"), "{quiet}");
    }
}
