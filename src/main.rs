//! The `dsmpc` command line: a thin layer over the library (no math here).

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
