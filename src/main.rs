//! The `mtpilco` binary: the command line with the bundled plugins.

/// A failed command prints its error and the chain of causes, never a backtrace (an error of
/// the user's, a config field say, is not a crash, whatever `RUST_BACKTRACE` says), and exits 1.
fn main() -> std::process::ExitCode {
    match mtpilco::cli::main(mtpilco::registry()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
