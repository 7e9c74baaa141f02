//! `magcal-cli`: calibrate three-axis magnetometer logs.
//!
//! Every error ends the program with one line on stderr and exit status 1 (2 for usage errors).
//! The commands are defined in [`cli`]; each does its work in its own module, the calibration
//! itself in the log library ([`magcal_io::workflow`]).

mod apply;
mod calibrate;
mod cli;
mod export;
mod files;
mod fleet;
mod live;
mod report;
mod signals;
mod simulate;
mod summary;
mod table;

use std::io::Write;
use std::process::ExitCode;

use clap::FromArgMatches;

use crate::cli::{Cli, Command, Flags, command_line};

fn main() -> ExitCode {
    let cli = match Cli::from_arg_matches_mut(&mut command_line().get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    signals::remove_temporaries_on_signal();
    let result = cli.command.files().claim().and_then(|()| match cli.command {
        Command::Calibrate(args) => calibrate::run(&args),
        Command::History(args) => fleet::history(&args),
        Command::Live(args) => live::run(&args),
        Command::Apply(args) => apply::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Completions { shell } => {
            // Written whole, so that a closed pipe is an error here, not a panic inside clap.
            let mut script = Vec::new();
            clap_complete::generate(shell, &mut command_line(), "magcal-cli", &mut script);
            std::io::stdout().write_all(&script).map_err(anyhow::Error::from)
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of standard output went away (`| head -1`): what it wanted it has; as a
        // Unix tool ends on SIGPIPE, end quietly.
        Err(e) if closed_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the context chain, outermost first; the log library's settings as flags.
            let msg: Vec<String> = e
                .chain()
                .map(|c| c.downcast_ref::<magcal_io::Error>().map_or_else(|| c.to_string(), |io| io.render(&Flags)))
                .collect();
            let _ = writeln!(std::io::stderr(), "magcal-cli: error: {}", msg.join(": "));
            ExitCode::FAILURE
        }
    }
}

/// Whether `e` comes from writing to a pipe whose reader has gone.
fn closed_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            || c.downcast_ref::<magcal_io::Error>().and_then(magcal_io::Error::io_kind)
                == Some(std::io::ErrorKind::BrokenPipe)
    })
}

#[cfg(test)]
mod generated {
    //! The man pages and completions in the repository (docs/man, docs/completions) are generated
    //! from the CLI's definition; this test fails when they are stale. `MAGCAL_BLESS=1 cargo test
    //! -p magcal-cli generated` rewrites them.

    use crate::cli::Cli;
    use clap::CommandFactory;
    use std::path::Path;

    fn check_or_write(path: &Path, text: &[u8], stale: &mut Vec<String>) {
        if std::env::var_os("MAGCAL_BLESS").is_some() {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, text).unwrap();
        } else if std::fs::read(path).ok().as_deref() != Some(text) {
            stale.push(path.display().to_string());
        }
    }

    #[test]
    fn man_pages_and_completions_are_current() {
        let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs");
        let mut stale = Vec::new();
        let cli = Cli::command();
        let mut pages = vec![("magcal-cli".to_string(), cli.clone())];
        for sub in cli.get_subcommands().filter(|s| s.get_name() != "help") {
            // A page is named after its command line ("magcal-cli calibrate"); clap wants a
            // 'static name for it, and a test may leak a few bytes.
            let title: &'static str = Box::leak(format!("magcal-cli {}", sub.get_name()).into_boxed_str());
            pages.push((format!("magcal-cli-{}", sub.get_name()), sub.clone().name(title)));
        }
        for (name, command) in pages {
            let mut page = Vec::new();
            clap_mangen::Man::new(command).title(name.to_uppercase()).render(&mut page).unwrap();
            check_or_write(&docs.join("man").join(format!("{name}.1")), &page, &mut stale);
        }
        for (shell, file) in [
            (clap_complete::Shell::Bash, "magcal-cli.bash"),
            (clap_complete::Shell::Zsh, "_magcal-cli"),
            (clap_complete::Shell::Fish, "magcal-cli.fish"),
        ] {
            let mut script = Vec::new();
            clap_complete::generate(shell, &mut Cli::command(), "magcal-cli", &mut script);
            check_or_write(&docs.join("completions").join(file), &script, &mut stale);
        }
        assert!(
            stale.is_empty(),
            "stale generated files (run MAGCAL_BLESS=1 cargo test -p magcal-cli generated): {stale:?}"
        );
    }
}

#[cfg(test)]
mod options {
    //! The command line offers every option of a calibration request and no other calibration
    //! option: its flags are built from the log library's table (`options::OPTIONS`), which
    //! Python is checked against too (python/tests/test_option_list.py).

    use crate::cli::{Cli, Flags};
    use clap::CommandFactory;
    use magcal_io::Setting;
    use magcal_io::error::Spelling;
    use magcal_io::options::{Category, OPTIONS};
    use std::collections::BTreeSet;

    fn flags(command: &str) -> BTreeSet<String> {
        let cli = Cli::command();
        let sub = cli.find_subcommand(command).expect("the command exists");
        sub.get_arguments().filter_map(|a| a.get_long().map(|l| format!("--{l}"))).collect()
    }

    #[test]
    fn calibrate_takes_every_option_and_live_every_one_but_the_reference_fits() {
        let all: BTreeSet<String> = OPTIONS.iter().map(|s| Flags.setting(s.setting)).collect();
        let reference: BTreeSet<String> =
            OPTIONS.iter().filter(|s| s.category == Category::Reference).map(|s| Flags.setting(s.setting)).collect();
        let reader = [
            Setting::Columns,
            Setting::Topic,
            Setting::JsonPointers,
            Setting::Units,
            Setting::Salvage,
            Setting::Instance,
        ]
        .map(|s| Flags.setting(s));
        let calibrate = flags("calibrate");
        let own = ["--output", "--quiet", "--table", "--device-from", "--jobs"].map(String::from);
        let expected: BTreeSet<String> = all.iter().chain(&reader).chain(&own).cloned().collect();
        assert_eq!(calibrate, expected);
        let live = flags("live");
        assert!(all.difference(&reference).all(|f| live.contains(f)));
        assert!(reference.iter().all(|f| !live.contains(f)), "live has no reference fit");
    }
}
