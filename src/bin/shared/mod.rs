//! What both binaries do around their commands: one malloc arena, the arguments parsed, and an
//! error printed with its causes, exit code 1 (clap exits 2 on a usage error itself).

use std::process::ExitCode;

/// Runs `run` on the parsed arguments and turns its outcome into the exit code.
pub fn start<C: clap::Parser>(run: impl FnOnce(C) -> anyhow::Result<ExitCode>) -> ExitCode {
    vip_review::alloc::one_malloc_arena();
    match run(C::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
