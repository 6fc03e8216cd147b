//! `waymark`: the command-line front end (envs, mazes, rollouts, datasets, training, evaluation,
//! benchmarks, recordings).

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Subcommand};

mod commands;

// Linked so its agents register themselves with the plugin interface.
use waymark_agents as _;

#[derive(clap::Parser)]
#[command(name = "waymark", version, about = "Offline goal-conditioned navigation benchmark")]
struct Cli {
    /// Register the mazes of this maze file (repeatable); `WAYMARK_MAZES` names a directory of them.
    #[arg(long, global = true, value_name = "FILE")]
    maze_file: Vec<std::path::PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List and describe registered environments.
    Envs {
        #[command(subcommand)]
        command: commands::envs::EnvsCommand,
    },
    /// Validate and show maze files.
    Maze {
        #[command(subcommand)]
        command: commands::maze::MazeCommand,
    },
    /// Roll out a policy (the oracle or random actions) and report success.
    Rollout(commands::rollout::RolloutArgs),
    /// Open-loop replay of an action sequence from a given physics state.
    Replay(commands::replay::ReplayArgs),
    /// Collect a D4RL-style offline dataset with the scripted oracle.
    Collect(commands::collect::CollectArgs),
    /// Inspect and validate offline datasets (.npz, D4RL .hdf5).
    Dataset {
        #[command(subcommand)]
        command: commands::dataset::DatasetCommand,
    },
    /// Train an agent offline (resumes an unfinished run).
    Train(commands::train::TrainArgs),
    /// Evaluate a trained run in its env and report success per task.
    Eval(commands::eval::EvalArgs),
    /// Train and evaluate agents x envs x seeds and write the success table.
    Bench(commands::bench::BenchArgs),
    /// Write the HTML report (charts, table) of a bench or run directory.
    Report(commands::report::ReportArgs),
    /// List agents, or print an agent's default config.
    Agents { name: Option<String> },
    /// List or show training presets.
    Presets {
        #[command(subcommand)]
        command: Option<commands::agents::PresetsCommand>,
    },
}

/// Lets every command take `--seed -1` or `--noise -0.5` as a value (to reject it with the
/// option's own message) instead of reading it as an unknown flag.
fn with_negative_numbers(command: clap::Command) -> clap::Command {
    command.allow_negative_numbers(true).mut_subcommands(with_negative_numbers)
}

fn main() -> ExitCode {
    // Output piped into `head` and the like: end quietly when the reader goes away, as Unix
    // tools do, instead of panicking in `println!` (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to the default, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match Cli::from_arg_matches(&with_negative_numbers(Cli::command()).get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    // Training and benches stop at a checkpoint on Slurm's SIGTERM or SIGUSR1 (waymark::preempt).
    if matches!(cli.command, Command::Train(_) | Command::Bench(_)) {
        waymark::preempt::install();
    }
    let result = waymark_registry::Registry::load(&cli.maze_file).map_err(anyhow::Error::from).and_then(|registry| match cli.command {
        Command::Envs { command } => commands::envs::run(command, &registry),
        Command::Maze { command } => commands::maze::run(command, &registry),
        Command::Rollout(args) => commands::rollout::run(args, &registry),
        Command::Replay(args) => commands::replay::run(args, &registry),
        Command::Collect(args) => commands::collect::run(args, &registry),
        Command::Dataset { command } => commands::dataset::run(command, &registry),
        Command::Train(args) => commands::train::run(args, &registry),
        Command::Eval(args) => commands::eval::run(args, &registry),
        Command::Bench(args) => commands::bench::run(args, &registry, &cli.maze_file),
        Command::Report(args) => commands::report::run(args, &registry),
        Command::Agents { name } => commands::agents::run_agents(name),
        Command::Presets { command } => commands::agents::run_presets(command),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if waymark::preempt::is_preempted(&e) => {
            eprintln!("{e:#}");
            ExitCode::from(waymark::preempt::EXIT_CODE)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
