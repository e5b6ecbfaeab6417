//! The `safeuav` command line: see `safeuav --help`.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`| head`) would panic; restore the default.
    #[cfg(unix)]
    // SAFETY: setting a signal disposition at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = match cli::Cli::try_parse() {
        Ok(args) => args,
        Err(e) => {
            // --help and --version print to stdout, usage errors to stderr; a write that fails
            // (a full disk) must not turn either into a panic.
            let printed = e.print().is_ok();
            return if e.use_stderr() {
                std::process::ExitCode::from(2)
            } else if printed {
                std::process::ExitCode::SUCCESS
            } else {
                std::process::ExitCode::FAILURE
            };
        }
    };
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            cli::write_stderr(format_args!("error: {e}"));
            std::process::ExitCode::FAILURE
        }
    }
}
