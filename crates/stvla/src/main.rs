//! `stvla`: the spatial-traces command-line program.

mod commands;
mod logging;

/// jemalloc, built to keep freed pages (`.cargo/config.toml`): the models re-allocate large
/// tensors every layer, and glibc's fresh mappings cost page faults each time.
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

use clap::{Parser, Subcommand};

/// The version line, with the devices this binary runs models on (as `model info` says them).
fn version() -> &'static str {
    static VERSION: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    VERSION.get_or_init(|| {
        format!(
            "{} (devices: {})",
            env!("CARGO_PKG_VERSION"),
            st_model::device::supported_devices()
        )
    })
}

/// Spatial Traces for VLA policies: tracking, traced depth, simulation, data, models, training.
#[derive(Parser, Debug)]
#[command(name = "stvla", version = version(), about, long_about = None)]
struct Cli {
    /// More log output (`-v`: debug, `-vv`: trace); `RUST_LOG` overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Only warnings and errors, and no progress bars.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The default ST-VLA policy on one episode of each task: videos with traces, table, chart.
    Demo(commands::demo::Args),
    /// Run the Spatial Traces pipeline over a folder of frames (traces drawn into depth and RGB).
    Trace(commands::trace::Args),
    /// Track given query points through a folder of frames.
    Track(commands::track::Args),
    /// The Bridge tabletop simulator: run, record, render, replay.
    Sim(commands::sim::Args),
    /// Datasets: inspect, statistics, export, sample.
    Data(commands::data::Args),
    /// Models: info, init, forward, act.
    Model(commands::model::Args),
    /// Metric depth from one RGB image with ZoeDepth (16-bit PNG in mm + colour preview).
    Depth(commands::depth::Args),
    /// Serve a policy over openpi's websocket protocol.
    Serve(commands::serve::Args),
    /// Closed-loop evaluation in the simulator: GCS and SR per task, table, chart, videos.
    Eval(commands::eval::Args),
    /// Train: LoRA fine-tuning or tiny models from scratch; resume; export.
    Train(Box<commands::train::Args>),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    logging::init(cli.verbose, cli.quiet);
    let result = match cli.command {
        Command::Demo(a) => commands::demo::run(a),
        Command::Trace(a) => commands::trace::run(a),
        Command::Track(a) => commands::track::run(a),
        Command::Sim(a) => commands::sim::run(a),
        Command::Data(a) => commands::data::run(a),
        Command::Model(a) => commands::model::run(a),
        Command::Depth(a) => commands::depth::run(a),
        Command::Serve(a) => commands::serve::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Train(a) => commands::train::run(*a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("stvla: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
