//! `estlab` — which estimator should reconstruct a pendulum's velocity?
//!
//! The command line over the estlab crates: run an experiment, list and validate
//! experiment files, merge shards. Exit codes: 0 success, 2 bad input (nothing is
//! written), 1 a failure while running, 130 interrupted (previous outputs kept).

mod pipeline;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// A laboratory for state estimation: EKFs, UKF, CKF, IEKF, EnKF, particle
/// filters, adaptive filters, RTS smoothers and naive differencing, compared on
/// seeded scenarios of the shipped plants and on replayed logs.
#[derive(Debug, Parser)]
#[command(name = "estlab", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run an experiment: every estimator on every scenario, seeded Monte-Carlo.
    Experiment(pipeline::ExperimentArgs),
    /// List the experiments in experiments/ with their descriptions.
    List {
        /// Folder of experiment files.
        #[arg(long, default_value = "experiments")]
        dir: PathBuf,
    },
    /// Check an experiment file, or a model file alone, without running anything.
    Validate {
        /// Experiment name (experiments/<name>.yaml) or path, or a model file (plants/<name>.yaml).
        experiment: String,
    },
    /// Print a model file's states, readings, inputs, parameters and symbolic Jacobians.
    Plant {
        /// The model file (plants/<name>.yaml).
        file: String,
    },
    /// Merge the shards of an experiment (or re-aggregate its runs.parquet) into
    /// the full tables and reports.
    Aggregate(pipeline::AggregateArgs),
    /// Write the scripts that run an experiment as a Slurm job array (or a
    /// Kubernetes Indexed Job) of shards and merge them.
    Plan(pipeline::PlanArgs),
    /// Replay a log of real hardware (CSV) through every estimator, open loop,
    /// with no experiment file.
    Replay(pipeline::ReplayArgs),
    /// Choose each model-based estimator's noise scales (q_scale, r_scale) from
    /// the data, with 95 % intervals: reports/<exp>/tuning.md and tuning.csv.
    Tune(pipeline::TuneArgs),
    /// Fit the plant's parameters to logs or runs (prediction-error method),
    /// with 95 % profile-likelihood intervals, checked on held-out logs:
    /// reports/<name>/identification.md, .csv and identified-plant.yaml.
    Identify(pipeline::IdentifyArgs),
}

/// How a command failed.
#[derive(Debug)]
pub enum Failure {
    /// The user's input is wrong; exit 2.
    BadInput(anyhow::Error),
    /// Something failed while running; exit 1.
    Run(anyhow::Error),
    /// Ctrl-C or SIGTERM; exit 130.
    Interrupted(String),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    estlab_sim::log::set_parquet_reader(estlab_tables::logs::read_parquet_columns);
    let result = match cli.command {
        Command::Experiment(args) => pipeline::experiment(&args),
        Command::List { dir } => pipeline::list(&dir),
        Command::Validate { experiment } => pipeline::validate(&experiment),
        Command::Plant { file } => pipeline::plant(&file),
        Command::Aggregate(args) => pipeline::aggregate(&args),
        Command::Plan(args) => pipeline::plan(&args),
        Command::Replay(args) => pipeline::replay(&args),
        Command::Tune(args) => pipeline::tune(&args),
        Command::Identify(args) => pipeline::identify(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::BadInput(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(Failure::Run(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
        Err(Failure::Interrupted(what)) => {
            eprintln!("interrupted: {what}");
            ExitCode::from(130)
        }
    }
}
