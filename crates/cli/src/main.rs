//! The installable `geotask` binary (`cargo install --path crates/cli`): the same command tree
//! as `cargo xtask`, under its own name.

fn main() -> std::process::ExitCode {
    geotask_cli::main_as(geotask_cli::BIN_NAME)
}
