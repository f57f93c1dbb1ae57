//! geotask's command line: the installable `geotask` binary and, under the name `cargo xtask`,
//! the in-repo entry point. Orchestration only — every algorithm lives in a library crate.
//!
//! Every subcommand prints a human-readable result, or with `--json` exactly one JSON document
//! on stdout; logs and progress bars go to stderr. Errors print one line and exit non-zero.
//! [`main_as`] runs the whole command tree under a given program name (`geotask` for the
//! installed binary, `cargo xtask` inside a checkout), so `--help`, the shell completions and
//! the man pages name the program the user typed.

mod bench;
mod candidates;
mod completions;
mod convert;
mod demo;
mod eval;
mod export;
mod faults;
mod features;
mod features_eval;
mod fk;
mod r#gen;
mod ik;
mod inspect;
mod output;
mod priors;
mod render;
mod reproduce;
mod servo;
mod stats;
mod table3;
mod table51;
mod table6;
mod table7;
mod teach;
mod train;
mod train_covgs;
// subcommand modules: add `mod <name>;` above this line

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// geotask: learn geometric task constraints from demonstration videos and servo a Kinova Gen3.
#[derive(Parser)]
#[command(name = "geotask", version, about)]
struct Cli {
    /// Print one machine-readable JSON document on stdout instead of the human summary.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the main job on the embedded default (shows every stage that exists).
    Demo(demo::Args),
    /// Chapter 4 statistics: Cohen's kappa and the coverage threshold.
    #[command(subcommand)]
    Stats(stats::Command),
    /// The derived graph priors of the PP, PL and LL constraint types (5.4.1).
    Priors(priors::Args),
    /// Kinova Gen3 forward kinematics (and Jacobian) of configurations.
    Fk(fk::Args),
    /// Kinova Gen3 inverse kinematics to a position (and orientation).
    Ik(ik::Args),
    /// What a demo set (MCAP file, rosbag2 bag or folder of frames) holds: topics, image
    /// topic, metadata.
    Inspect(inspect::Args),
    /// ORB keypoints, descriptors and line segments of one image.
    Features(features::Args),
    /// ORB repeatability and matching score under known homographies (vs OpenCV's protocol).
    FeaturesEval(features_eval::Args),
    /// Simulated demonstration / robot videos of a task as MCAP files (with ground truth).
    Gen(r#gen::Args),
    /// One simulated frame of a task as a PNG.
    Render(render::Args),
    /// Closed-loop visual servoing of the simulated Gen3 (oracle / tracked / calibrated IBVS /
    /// learned task functions with the long/short-term tracker).
    Servo(servo::Args),
    /// From nothing to a servoed task: human demos, a task function per constraint, learned
    /// closed-loop trials, success table, curves and run log (Ch. 7).
    Teach(teach::Args),
    /// Train a graph task function on demo videos with VGS-IL (Ch. 5).
    Train(train::Args),
    /// Acc and ConAcc of a trained task function on videos (Table 5.1).
    Eval(eval::Args),
    /// Table 5.1 on the simulator: train and evaluate each graph encoder per task.
    Table51(table51::Args),
    /// Tables 6.2-6.5 on the simulator: CoVGS-IL, VGS-IL and hand-tracking on hammering
    /// (PP, LL) per hammer, beside the thesis's; `--fig66` draws Fig. 6.6's analogue.
    Table6(table6::Args),
    /// Table 7.4 on the simulator: hammering success of the baselines (replay, behaviour
    /// cloning, hand-tracking), the references and the learned system, beside the thesis's.
    Table7(table7::Args),
    /// Tables 3.1-3.3 on the simulator: the Chapter 3 pixel task function on adaptive UVS.
    Table3(table3::Args),
    /// Every table command in one resumable, shardable run that writes the results page
    /// (docs/RESULTS.md): each thesis table beside ours, with its command, the machine, the
    /// date and the revision.
    Reproduce(reproduce::Args),
    /// How often the candidates of simulated frames contain a correct instance (Acc's ceiling).
    Candidates(candidates::Args),
    /// An MCAP demo set as a rosbag2 sqlite3 (`.db3`) bag folder.
    Convert(convert::Args),
    /// A trained run's weights as safetensors for PyTorch (with an example frame to check).
    Export(export::Args),
    /// The fault campaign: closed-loop trials under faults with the safety counters (resumable).
    Faults(faults::Args),
    /// Shell completions (bash, zsh, fish, elvish, PowerShell) on stdout.
    Completions(completions::CompletionsArgs),
    /// Man pages (roff), one per subcommand, into a folder.
    Man(completions::ManArgs),
    /// Time the hot paths (criterion) against their reference tools (OpenCV, PyTorch, when
    /// the named Python has them) and targets, with the machine and its load.
    Bench(bench::Args),
    // subcommands: add a variant above this line
}

/// The installed binary's name (`cargo install --path crates/cli`).
pub const BIN_NAME: &str = "geotask";

/// The clap command tree under the program name `name` (`geotask`, `cargo xtask`).
fn command_named(name: &'static str) -> clap::Command {
    Cli::command().name(name).bin_name(name)
}

/// Parses the process's arguments under the program name `name`, runs the subcommand and
/// prints its report; the exit code is non-zero with one line on stderr when it fails.
pub fn main_as(name: &'static str) -> std::process::ExitCode {
    let cli = match Cli::from_arg_matches(&command_named(name).get_matches()) {
        Ok(cli) => cli,
        Err(err) => err.exit(),
    };
    let result = match cli.command {
        Command::Demo(args) => demo::run(args),
        Command::Stats(cmd) => stats::run(cmd),
        Command::Priors(args) => priors::run(args),
        Command::Fk(args) => fk::run(args),
        Command::Ik(args) => ik::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Features(args) => features::run(args),
        Command::FeaturesEval(args) => features_eval::run(args),
        Command::Gen(args) => r#gen::run(args),
        Command::Render(args) => render::run(args),
        Command::Servo(args) => servo::run_cmd(args),
        Command::Teach(args) => teach::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Table51(args) => table51::run(args),
        Command::Table3(args) => table3::run(args),
        Command::Table6(args) => table6::run(args),
        Command::Table7(args) => table7::run(args),
        Command::Reproduce(args) => reproduce::run(args),
        Command::Candidates(args) => candidates::run(args),
        // Both describe the installed program, whichever name ran them: a shell completes
        // `geotask`, and `man geotask-servo` is the page a user looks for.
        Command::Convert(args) => convert::run(args),
        Command::Export(args) => export::run(args),
        Command::Faults(args) => faults::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Completions(args) => completions::completions(args, command_named(BIN_NAME)),
        Command::Man(args) => completions::man(args, command_named(BIN_NAME)),
        // dispatch: add an arm above this line
    };
    match result {
        Ok(report) => {
            report.print(cli.json);
            std::process::ExitCode::SUCCESS
        }
        Err(err) => {
            // One line, the whole cause chain: "error: reading x.png: file not found".
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
