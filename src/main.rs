//! The `mtpilco` binary: the command line with the bundled plugins.

fn main() -> std::process::ExitCode {
    mtpilco::cli::run(mtpilco::registry())
}
