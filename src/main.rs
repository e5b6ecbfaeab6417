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
    // The Vulkan loader's Wayland support asks libwayland for a display while wgpu looks for
    // adapters; without XDG_RUNTIME_DIR (a service, ssh, CI) libwayland prints "error:
    // XDG_RUNTIME_DIR is invalid or not set" on every run that succeeds. safeuav never draws to a
    // display: an absolute WAYLAND_DISPLAY that does not exist makes that probe fail quietly.
    #[cfg(unix)]
    if std::env::var_os("WAYLAND_DISPLAY").is_none() && !std::env::var("XDG_RUNTIME_DIR").is_ok_and(|d| d.starts_with('/')) {
        // SAFETY: at start-up, before any thread exists.
        unsafe { std::env::set_var("WAYLAND_DISPLAY", "/nonexistent/safeuav-no-display") };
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
