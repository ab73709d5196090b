//! Progress bars with rate and ETA on stderr (hidden with `-q` or when stderr is not a terminal).

use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A progress bar, or nothing when quiet.
#[derive(Clone)]
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    /// `len` = total units when known; `unit` names them ("frames").
    pub fn new(len: Option<u64>, prefix: &str, unit: &str, quiet: bool) -> Self {
        let target = if quiet { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr() };
        let bar = ProgressBar::with_draw_target(len, target);
        let template = if len.is_some() {
            format!(
                "{{prefix:>12.bold}} [{{elapsed_precise}}] {{wide_bar:.cyan/blue}} {{pos}}/{{len}} {unit} {{per_sec}} ETA {{eta}} {{msg}}"
            )
        } else {
            format!("{{prefix:>12.bold}} [{{elapsed_precise}}] {{spinner}} {{pos}} {unit} {{per_sec}} {{msg}}")
        };
        bar.set_style(ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()).progress_chars("=> "));
        bar.set_prefix(prefix.to_string());
        if !quiet {
            bar.enable_steady_tick(Duration::from_millis(250));
        }
        Progress { bar }
    }

    pub fn hidden() -> Self {
        Progress { bar: ProgressBar::hidden() }
    }

    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
    }

    pub fn set_position(&self, n: u64) {
        self.bar.set_position(n);
    }

    pub fn set_length(&self, n: u64) {
        self.bar.set_length(n);
    }

    pub fn set_message(&self, msg: impl Into<String>) {
        self.bar.set_message(msg.into());
    }

    /// Prints a line above the bar (or plainly when hidden and `always`).
    pub fn println(&self, line: impl AsRef<str>) {
        self.bar.println(line.as_ref());
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
