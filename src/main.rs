//! The `mtpilco` binary: the command line with the bundled plugins.

fn main() -> anyhow::Result<()> {
    mtpilco::cli::main(mtpilco::registry())
}
