use serde::{Deserialize, Serialize};

use super::{Medium, Payload, Plan, Receive};

/// What the receiver saw.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Summary {
    /// One-way latencies of the paced messages, in ns.
    pub latencies_ns: Vec<u64>,
    pub burst_received: u64,
    pub burst_first_ns: u64,
    pub burst_last_ns: u64,
    /// Frames whose pixels did not match what the sender wrote.
    pub corrupt: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    pub transport: Medium,
    pub payload: Payload,
    pub receive: Receive,
    pub payload_bytes: usize,
    pub sent: u64,
    pub received: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
    pub burst_sent: u64,
    pub burst_received: u64,
    pub throughput_msg_s: f64,
    pub throughput_mib_s: f64,
    pub corrupt: u64,
}

/// The p-th percentile of sorted values by nearest rank; None when there are none.
pub fn nearest_rank<T: Copy>(sorted: &[T], p: f64) -> Option<T> {
    let last = sorted.len().checked_sub(1)?;
    sorted
        .get(((p / 100.0) * last as f64).round() as usize)
        .copied()
}

/// A percentile of latencies in ns, in microseconds.
fn percentile(sorted: &[u64], p: f64) -> f64 {
    nearest_rank(sorted, p).map_or(f64::NAN, |ns| ns as f64 / 1e3)
}

impl Row {
    pub fn new(
        transport: Medium,
        payload: Payload,
        receive: Receive,
        plan: Plan,
        sent: u64,
        summary: Summary,
    ) -> Self {
        let payload_bytes = match payload {
            Payload::Frame => (super::FRAME_WIDTH * super::FRAME_HEIGHT * 3) as usize,
            Payload::Small => core::mem::size_of::<trackdrop_messages::Ping>(),
        };
        let mut sorted = summary.latencies_ns.clone();
        sorted.sort_unstable();
        let span_s = summary.burst_last_ns.saturating_sub(summary.burst_first_ns) as f64 / 1e9;
        let throughput = if summary.burst_received > 1 && span_s > 0.0 {
            (summary.burst_received - 1) as f64 / span_s
        } else {
            f64::NAN
        };
        let mean = sorted.iter().sum::<u64>() as f64 / sorted.len().max(1) as f64 / 1e3;
        Self {
            transport,
            payload,
            receive,
            payload_bytes,
            sent,
            received: sorted.len(),
            p50_us: percentile(&sorted, 50.0),
            p99_us: percentile(&sorted, 99.0),
            max_us: sorted.last().map_or(f64::NAN, |&v| v as f64 / 1e3),
            mean_us: mean,
            burst_sent: plan.burst,
            burst_received: summary.burst_received,
            throughput_msg_s: throughput,
            throughput_mib_s: throughput * payload_bytes as f64 / (1024.0 * 1024.0),
            corrupt: summary.corrupt,
        }
    }
}

pub fn table(rows: &[Row]) -> String {
    let mut out = format!(
        "{:<9} {:<7} {:<6} {:>8} {:>11} {:>9} {:>9} {:>9} {:>9} {:>12} {:>10} {:>12}\n",
        "transport",
        "payload",
        "recv",
        "bytes",
        "recv/sent",
        "p50 us",
        "p99 us",
        "max us",
        "mean us",
        "burst msg/s",
        "MiB/s",
        "burst recv"
    );
    let lower = |v: &dyn core::fmt::Debug| format!("{v:?}").to_lowercase();
    for r in rows {
        out += &format!(
            "{:<9} {:<7} {:<6} {:>8} {:>11} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>12.0} {:>10.1} {:>12}\n",
            lower(&r.transport),
            lower(&r.payload),
            lower(&r.receive),
            r.payload_bytes,
            format!("{}/{}", r.received, r.sent),
            r.p50_us,
            r.p99_us,
            r.max_us,
            r.mean_us,
            r.throughput_msg_s,
            r.throughput_mib_s,
            format!("{}/{}", r.burst_received, r.burst_sent),
        );
        if r.corrupt > 0 {
            out += &format!("  !! {} corrupt frames\n", r.corrupt);
        }
    }
    for mode in [Receive::Event, Receive::Poll] {
        let find = |p: Payload| {
            rows.iter()
                .find(|r| r.transport == Medium::Iceoryx2 && r.payload == p && r.receive == mode)
        };
        if let (Some(frame), Some(small)) = (find(Payload::Frame), find(Payload::Small)) {
            out += &format!(
                "iceoryx2 ({}): frame p99 {:.1} us (target < 20 us): {}; frame/small p99 {:.2} (target <= 2): {}\n",
                lower(&mode),
                frame.p99_us,
                verdict(frame.p99_us < 20.0),
                frame.p99_us / small.p99_us,
                verdict(frame.p99_us / small.p99_us <= 2.0),
            );
        }
    }
    out
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "met"
    } else {
        "NOT met"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_pick_the_nearest_rank() {
        let sorted: Vec<u64> = (1..=100).map(|v| v * 1000).collect();
        assert_eq!(percentile(&sorted, 50.0), 51.0);
        assert_eq!(percentile(&sorted, 99.0), 99.0);
        assert_eq!(percentile(&sorted, 100.0), 100.0);
        assert!(percentile(&[], 50.0).is_nan());
    }
}
