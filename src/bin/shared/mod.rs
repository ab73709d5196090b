//! What both binaries do around their commands: one malloc arena, the arguments parsed, and an
//! error printed with its causes, exit code 1 (clap exits 2 on a usage error itself).

use std::process::ExitCode;

/// Runs `run` on the parsed arguments and turns its outcome into the exit code.
pub fn start<C: clap::Parser>(run: impl FnOnce(C) -> anyhow::Result<ExitCode>) -> ExitCode {
    vip_review::alloc::one_malloc_arena();
    match run(C::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", message(&e));
            ExitCode::from(1)
        }
    }
}

/// An error with its causes, each cause once: one whose text the message already holds (an
/// error that names its source in its own message) is not repeated; then [`printable`].
pub fn message(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    printable(&text)
}

/// Text from the outside world (file contents, names) made safe for a terminal: control
/// characters (an ANSI escape in a navigation log) shown escaped, `\u{1b}`, and anything past
/// [`MAX_MESSAGE`] characters cut, saying how much was.
pub fn printable(text: &str) -> String {
    let mut out = String::with_capacity(text.len().min(MAX_MESSAGE + 64));
    for (n, c) in text.chars().enumerate() {
        if n == MAX_MESSAGE {
            out.push_str(&format!("… ({} more characters)", text.chars().count() - n));
            break;
        }
        if c.is_control() && c != '\n' {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// The longest message printed whole.
pub const MAX_MESSAGE: usize = 2000;
