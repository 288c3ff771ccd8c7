//! The terminal side of a run: a progress bar on stderr and the run's messages.

use std::io::IsTerminal;

use cairn_planner::{AuditRecord, LogLevel, PhaseTimes, PlanObserver, StepEvent};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Shows progress on stderr and forwards every event to an optional second observer (the MCAP
/// recorder). The bar is hidden when stderr is not a terminal or with `--quiet`; informational
/// messages are printed unless `--quiet`, warnings and errors always.
pub struct CliObserver<'a> {
    bar: ProgressBar,
    quiet: bool,
    next: Option<&'a mut dyn PlanObserver>,
    /// The steps' phase times, summed.
    phases: PhaseTimes,
    /// The audited placements (`cairn plan --audit`), in order.
    pub audit: Vec<AuditRecord>,
}

impl<'a> CliObserver<'a> {
    /// A bar over `expected` placed stones, or a counter without a bar when the count is not
    /// known in advance (`None`: stones drawn with replacement).
    pub fn new(expected: Option<u64>, quiet: bool, next: Option<&'a mut dyn PlanObserver>) -> Self {
        let (bar, template) = match expected {
            Some(n) => (
                ProgressBar::new(n),
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} placed · {msg}",
            ),
            None => {
                (ProgressBar::no_length(), "{spinner} [{elapsed_precise}] {pos} placed · {msg}")
            }
        };
        if quiet || !std::io::stderr().is_terminal() {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        }
        bar.set_style(
            ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        CliObserver { bar, quiet, next, phases: PhaseTimes::default(), audit: Vec::new() }
    }

    /// Removes the bar from the terminal and, unless quiet, logs where the steps' time went.
    pub fn finish(&mut self) {
        self.bar.finish_and_clear();
        let p = self.phases;
        let text = format!(
            "time by phase (wall-clock seconds summed over the steps; work done side by side counts \
             in each of its phases): kernels {:.1}, metrics \
             {:.1}, stability {:.1}, exact {:.1}, physics {:.1}, assembly {:.1}, update {:.1}",
            p.kernels_s,
            p.metrics_s,
            p.stability_s,
            p.exact_s,
            p.physics_s,
            p.assembly_s,
            p.update_s
        );
        self.on_message(LogLevel::Info, &text);
    }
}

impl PlanObserver for CliObserver<'_> {
    fn on_step(&mut self, event: &StepEvent) {
        let (sum, t) = (&mut self.phases, &event.times);
        sum.kernels_s += t.kernels_s;
        sum.metrics_s += t.metrics_s;
        sum.stability_s += t.stability_s;
        sum.exact_s += t.exact_s;
        sum.physics_s += t.physics_s;
        sum.assembly_s += t.assembly_s;
        sum.update_s += t.update_s;
        self.bar.set_position(event.n_placed as u64);
        self.bar.set_message(format!(
            "step {} · layer {} · density {:.3}",
            event.step + 1,
            event.layer + 1,
            event.density
        ));
        if let Some(next) = self.next.as_deref_mut() {
            next.on_step(event);
        }
    }

    fn on_audit(&mut self, record: &AuditRecord) {
        self.audit.push(record.clone());
        if let Some(next) = self.next.as_deref_mut() {
            next.on_audit(record);
        }
    }

    fn on_message(&mut self, level: LogLevel, text: &str) {
        // `--quiet` hides progress: warnings and errors are about the result and always shown.
        if !self.quiet || level != LogLevel::Info {
            let prefix = match level {
                LogLevel::Info => "",
                LogLevel::Warning => "warning: ",
                LogLevel::Error => "error: ",
            };
            self.bar.suspend(|| {
                #[allow(clippy::print_stderr, reason = "the CLI's own log output")]
                {
                    eprintln!("{prefix}{text}");
                }
            });
        }
        if let Some(next) = self.next.as_deref_mut() {
            next.on_message(level, text);
        }
    }
}
