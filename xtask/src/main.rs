//! `cargo xtask`: the in-repo entry point of geotask's command line (rust-analyzer's
//! convention); the commands live in `geotask-cli`, which also installs as `geotask`.

fn main() -> std::process::ExitCode {
    geotask_cli::main_as("cargo xtask")
}
