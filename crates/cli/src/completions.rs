//! `geotask completions` and `geotask man`: shell completions (`clap_complete`) and roff man
//! pages (`clap_mangen`) generated from the same command tree the binary parses, so they never
//! drift from the options.

use crate::output::{Report, refuse_existing};
use anyhow::Context;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `completions`.
#[derive(clap::Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

/// Arguments of `man`.
#[derive(clap::Args)]
pub struct ManArgs {
    /// Folder for the pages (`<program>.1`, `<program>-<subcommand>.1`); created if missing.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace pages that already exist in the folder.
    #[arg(long)]
    pub force: bool,
}

/// Generates the completion script of `shell` for `command`. Without `--json` the report's
/// text is the script itself (`geotask completions bash > /etc/bash_completion.d/geotask`).
pub fn completions(args: CompletionsArgs, mut command: clap::Command) -> anyhow::Result<Report> {
    let name = command.get_name().to_owned();
    let mut script = Vec::new();
    clap_complete::generate(args.shell, &mut command, name.clone(), &mut script);
    let script = String::from_utf8(script).context("the completion script is not UTF-8")?;
    Ok(Report {
        json: json!({ "program": name, "shell": args.shell.to_string(), "script": script }),
        human: script,
    })
}

/// Writes one man page for the program and one per subcommand (`git`'s naming:
/// `geotask-servo.1`), each atomically; refuses to replace existing pages without `--force`.
pub fn man(args: ManArgs, command: clap::Command) -> anyhow::Result<Report> {
    let command = command.version(env!("CARGO_PKG_VERSION"));
    let name = command.get_name().replace(' ', "-");
    let mut pages = vec![(format!("{name}.1"), command.clone())];
    for sub in command.get_subcommands().filter(|s| s.get_name() != "help") {
        let page = format!("{name}-{}", sub.get_name());
        pages.push((
            format!("{page}.1"),
            sub.clone().name(page).version(env!("CARGO_PKG_VERSION")),
        ));
    }
    if !args.force {
        for (file, _) in &pages {
            refuse_existing(&args.out.join(file), "a man page", "--force")?;
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut written = Vec::new();
    for (file, page) in pages {
        let mut roff = Vec::new();
        clap_mangen::Man::new(page)
            .render(&mut roff)
            .with_context(|| format!("rendering {file}"))?;
        let path = args.out.join(&file);
        geotask_atomic::write(&path, &roff)
            .with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    let human = format!(
        "{} man pages in {} (read one with `man -l {}`)",
        written.len(),
        args.out.display(),
        written[0].display()
    );
    Ok(Report {
        json: json!({ "out": args.out, "pages": written }),
        human,
    })
}
