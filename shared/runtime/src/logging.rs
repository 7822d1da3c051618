//! Logs go to stderr (the supervisor collects them), as text or as JSON lines; the lines at
//! `info` and above also wait in a small queue for the service's node to put them on the bus
//! (`system/log`) with its next heartbeat, so that the flight log and the ground show them.

use std::collections::VecDeque;
use std::fmt::Write;
use std::io::IsTerminal;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};
use trackdrop_messages::{FixedStr, LogLevel, LogLine};

/// Lines kept between two heartbeats (5 a second); past it the oldest go, counted.
const KEEP: usize = 64;

/// The lines of the process's logging, for its node.
static WAITING: Queue = Queue::new();

struct Queue(Mutex<Waiting>);

struct Waiting {
    lines: VecDeque<LogLine>,
    dropped: u64,
}

impl Queue {
    const fn new() -> Self {
        Self(Mutex::new(Waiting {
            lines: VecDeque::new(),
            dropped: 0,
        }))
    }

    fn push(&self, line: LogLine) {
        let mut waiting = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if waiting.lines.len() >= KEEP {
            waiting.lines.pop_front();
            waiting.dropped += 1;
        }
        waiting.lines.push_back(line);
    }

    fn take(&self) -> (Vec<LogLine>, u64) {
        let mut waiting = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let dropped = std::mem::take(&mut waiting.dropped);
        (waiting.lines.drain(..).collect(), dropped)
    }
}

pub fn init_logging(filter: &str, json: bool) {
    let filter = EnvFilter::try_new(filter).unwrap_or_else(|e| {
        eprintln!("invalid log filter `{filter}` ({e}); using `info`");
        EnvFilter::new("info")
    });
    let text = tracing_subscriber::fmt::layer()
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    let stderr = if json {
        text.json().boxed()
    } else {
        text.boxed()
    };
    // A second initialisation (tests running several services in one process) keeps the first.
    let _ = tracing_subscriber::registry()
        .with(stderr.with_filter(filter))
        .with(ToBus(&WAITING))
        .try_init();
}

/// The lines logged since the last call, oldest first; and how many were dropped for want of
/// room since then.
pub(crate) fn take_lines() -> (Vec<LogLine>, u64) {
    WAITING.take()
}

struct ToBus(&'static Queue);

impl<S: Subscriber> Layer<S> for ToBus {
    fn on_event(&self, event: &Event<'_>, _: Context<'_, S>) {
        let metadata = event.metadata();
        let level = match *metadata.level() {
            Level::ERROR => LogLevel::Error,
            Level::WARN => LogLevel::Warn,
            Level::INFO => LogLevel::Info,
            _ => return,
        };
        let mut text = Text::default();
        event.record(&mut text);
        let line = LogLine {
            level,
            target: FixedStr::truncated(metadata.target()),
            message: FixedStr::truncated(&text.0),
            ..Default::default()
        };
        self.0.push(line);
    }
}

/// The message first, then each field as `name=value`, as the text log writes them.
#[derive(Default)]
struct Text(String);

impl Visit for Text {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        let gap = if self.0.is_empty() { "" } else { " " };
        if field.name() == "message" {
            self.0 = format!("{value:?}{gap}{}", self.0);
        } else {
            let _ = write!(self.0, "{gap}{}={value:?}", field.name());
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        self.record_debug(field, &format_args!("{value}"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A queue of the test's own, as tests run side by side.
    fn logged(log: impl FnOnce()) -> (Vec<LogLine>, u64) {
        let queue: &'static Queue = Box::leak(Box::new(Queue::new()));
        let layer = tracing_subscriber::registry().with(ToBus(queue));
        tracing::subscriber::with_default(layer, log);
        queue.take()
    }

    #[test]
    fn info_and_above_wait_for_the_bus_with_their_fields_and_debug_does_not() {
        let (lines, dropped) = logged(|| {
            tracing::info!(state = "Approaching", refusal = ?Some(1), "planner");
            tracing::debug!("not for the bus");
            tracing::warn!("degraded: {}", "no gimbal");
        });
        assert_eq!(dropped, 0);
        let texts: Vec<(LogLevel, String)> = lines
            .iter()
            .map(|l| (l.level, l.message.as_str().to_owned()))
            .collect();
        assert_eq!(
            texts,
            [
                (
                    LogLevel::Info,
                    "planner state=Approaching refusal=Some(1)".to_owned()
                ),
                (LogLevel::Warn, "degraded: no gimbal".to_owned()),
            ]
        );
        assert!(lines[0].target.as_str().starts_with("trackdrop_runtime"));
    }

    #[test]
    fn a_flood_keeps_the_newest_lines_and_counts_the_rest() {
        let (lines, dropped) = logged(|| {
            for i in 0..KEEP + 10 {
                tracing::info!("line {i}");
            }
        });
        assert_eq!((lines.len(), dropped), (KEEP, 10));
        assert_eq!(lines[0].message.as_str(), "line 10");
    }
}
