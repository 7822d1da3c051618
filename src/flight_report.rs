//! `trackdrop report LOG.mcap`: what a flight log says, as a short Markdown report: the
//! engagement's timeline, the impact against the prediction, the frame-to-gimbal-command
//! latency from message stamps, frame drops, topic rates and each service's last counters.
//! It reads the JSON records generically (a `null` where a float was NaN stays harmless).

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::Value;
use trackdrop_messages::topics;
use trackdrop_record::{LogReader, FRAME_TOPIC};

#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The MCAP log (from the recorder service).
    pub log: PathBuf,
    /// Where to write the report (default: beside the log, `.md`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Default)]
struct Topic {
    count: u64,
    first_ns: u64,
    last_ns: u64,
}

/// What one pass over the log collects.
#[derive(Debug, Default)]
struct Flight {
    start_ns: Option<u64>,
    topics: BTreeMap<String, Topic>,
    /// Capture stamp -> publish time and sequence number of every frame.
    frames: HashMap<u64, (u64, u64)>,
    frame_seqs: Vec<u64>,
    /// (command stamp, capture stamp of the observation it follows), first per observation.
    commands: Vec<(u64, u64)>,
    followed: std::collections::HashSet<u64>,
    /// Capture stamps of the frames the detector processed (it publishes for every one).
    detected: std::collections::HashSet<u64>,
    events: Vec<(u64, &'static str, String)>,
    refusals: BTreeMap<String, u64>,
    last_plan: Option<Value>,
    plan_at_release: Option<Value>,
    impact: Option<Value>,
    release_ns: Option<u64>,
    /// The simulator's UAV position (stamp, NED) at 50 Hz, to see where the release happened.
    uav_truth: Vec<(u64, [f64; 3])>,
    heartbeats: BTreeMap<String, Value>,
    /// The autopilot's answers: (command, outcome) -> count.
    acks: BTreeMap<(String, String), u64>,
    messages: u64,
    truncated: Option<String>,
}

fn f64_of(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn vec3(v: &Value) -> [f64; 3] {
    [f64_of(&v[0]), f64_of(&v[1]), f64_of(&v[2])]
}

impl Flight {
    fn event(&mut self, at_ns: u64, what: &'static str, detail: String) {
        if !self.events.iter().any(|(_, w, _)| *w == what) {
            self.events.push((at_ns, what, detail));
        }
    }

    fn record(&mut self, topic: &str, publish_ns: u64, data: &[u8]) {
        self.messages += 1;
        self.start_ns = Some(self.start_ns.map_or(publish_ns, |s| s.min(publish_ns)));
        let entry = self.topics.entry(topic.to_owned()).or_default();
        if entry.count == 0 {
            entry.first_ns = publish_ns;
        }
        entry.count += 1;
        entry.last_ns = entry.last_ns.max(publish_ns);
        let Ok(v) = serde_json::from_slice::<Value>(data) else {
            return;
        };
        let stamp = v["header"]["stamp_ns"].as_u64().unwrap_or(publish_ns);
        match topic {
            FRAME_TOPIC => {
                let seq = v["header"]["seq"].as_u64().unwrap_or(0);
                let published = v["published_ns"].as_u64().unwrap_or(0);
                self.frames.insert(stamp, (published, seq));
                self.frame_seqs.push(seq);
            }
            t if t == topics::DETECTIONS.name() => {
                self.detected.insert(stamp);
                if v["detections"].as_array().is_some_and(|d| !d.is_empty()) {
                    self.event(stamp, "first detection", String::new());
                }
            }
            t if t == topics::TRACKS.name() => {
                let primary = v["primary_id"].clone();
                let confirmed = v["has_primary"] == true
                    && v["tracks"].as_array().is_some_and(|tracks| {
                        tracks
                            .iter()
                            .any(|t| t["id"] == primary && t["status"] == "Confirmed")
                    });
                if confirmed {
                    self.event(stamp, "confirmed track", format!("track {primary}"));
                }
            }
            t if t == topics::GIMBAL_RATE_COMMAND.name() => {
                let update = v["track_update_ns"].as_u64().unwrap_or(0);
                if update > 0 && self.followed.insert(update) {
                    self.commands.push((stamp, update));
                }
            }
            t if t == topics::RELEASE_PLAN.name() => self.plan(stamp, v),
            t if t == topics::OPERATOR_COMMAND.name() => {
                let action = v["action"].as_str().unwrap_or("?").to_lowercase();
                let what = if action == "abort" {
                    "abort"
                } else {
                    "authorization"
                };
                self.event(stamp, what, format!("track {}", v["target_track_id"]));
            }
            t if t == topics::RELEASE_COMMAND.name() => {
                self.plan_at_release = self.last_plan.clone();
                self.release_ns.get_or_insert(stamp);
                self.event(stamp, "release", format!("track {}", v["track_id"]));
            }
            t if t == topics::SIM_TRUTH.name() && v["payload"] == "Carried" => {
                self.uav_truth.push((stamp, vec3(&v["uav_position_ned_m"])));
            }
            t if t == topics::SIM_TRUTH.name()
                && v["payload"] == "Landed"
                && self.impact.is_none() =>
            {
                self.event(
                    stamp,
                    "impact",
                    format!("miss {:.2} m", f64_of(&v["miss_m"])),
                );
                self.impact = Some(v);
            }
            t if t == topics::COMMAND_ACK.name() => self.ack(stamp, &v),
            t if t == topics::PAYLOAD.name() && v["state"] == "Released" => {
                self.payload_released(stamp, &v)
            }
            t if t == topics::HEARTBEAT.name() => {
                if let Some(source) = v["header"]["source"].as_str() {
                    self.heartbeats.insert(source.to_owned(), v.clone());
                }
            }
            _ => {}
        }
    }
}

impl Flight {
    fn plan(&mut self, stamp: u64, v: Value) {
        match v["state"].as_str() {
            Some("Approaching") => self.event(stamp, "approach", String::new()),
            Some("Armed") => self.event(stamp, "armed on the line", String::new()),
            Some("Refused") => {
                let why = v["refusal"].as_str().unwrap_or("?").to_owned();
                *self.refusals.entry(why).or_default() += 1;
            }
            _ => {}
        }
        self.last_plan = Some(v);
    }

    fn ack(&mut self, stamp: u64, v: &Value) {
        let what = v["what"].as_str().unwrap_or("?").to_owned();
        let outcome = v["outcome"].as_str().unwrap_or("?").to_owned();
        if what == "release" {
            let attempts = v["attempts"].as_u64().unwrap_or(0);
            let event = match outcome.as_str() {
                "Accepted" => "release accepted by the autopilot",
                "InProgress" => "release in progress on the autopilot",
                _ => "release not accepted",
            };
            self.event(stamp, event, format!("{outcome}, {attempts} sent"));
        }
        *self.acks.entry((what, outcome)).or_default() += 1;
    }

    fn payload_released(&mut self, stamp: u64, v: &Value) {
        let released = v["released_ns"].as_u64().unwrap_or(stamp);
        let requested = v["requested_ns"].as_u64().unwrap_or(0);
        let after = match requested {
            0 => String::new(),
            r => format!(
                ", {:.0} ms after the command",
                released.saturating_sub(r) as f64 * 1e-6
            ),
        };
        self.event(
            released,
            "payload released (autopilot)",
            format!("{}{after}", v["evidence"].as_str().unwrap_or("?")),
        );
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    crate::bench::nearest_rank(sorted, p).unwrap_or(f64::NAN)
}

fn latency_row(name: &str, mut ms: Vec<f64>) -> String {
    ms.sort_by(f64::total_cmp);
    format!(
        "| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
        ms.len(),
        percentile(&ms, 50.0),
        percentile(&ms, 95.0),
        percentile(&ms, 99.0),
        ms.last().copied().unwrap_or(f64::NAN)
    )
}

fn render(flight: &Flight, log: &Path) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Flight report: {}\n", log.display());
    let _ = writeln!(out, "{} messages", flight.messages);
    if let Some(why) = &flight.truncated {
        let _ = writeln!(
            out,
            "\nThe log ends early (its recorder did not close it): {why}"
        );
    }
    engagement(&mut out, flight);
    latency(&mut out, flight);
    frames(&mut out, flight);
    topics_and_services(&mut out, flight);
    out
}

/// The timeline, the impact against the plan, the refusals.
fn engagement(out: &mut String, flight: &Flight) {
    let start = flight.start_ns.unwrap_or(0);
    let at = |ns: u64| ns.saturating_sub(start) as f64 * 1e-9;
    let _ = writeln!(
        out,
        "\n## Engagement\n\n| t (s) | event | |\n|---:|---|---|"
    );
    let mut events = flight.events.clone();
    events.sort_by_key(|(ns, _, _)| *ns);
    for (ns, what, detail) in &events {
        let _ = writeln!(out, "| {:.2} | {what} | {detail} |", at(*ns));
    }
    if let Some(truth) = &flight.impact {
        let impact = vec3(&truth["payload_ned_m"]);
        let target = vec3(&truth["target_at_impact_ned_m"]);
        let _ = writeln!(
            out,
            "\nactual impact      ({:.2}, {:.2}) m NE",
            impact[0], impact[1]
        );
        let _ = writeln!(
            out,
            "target at impact   ({:.2}, {:.2}) m NE",
            target[0], target[1]
        );
        if let Some(plan) = &flight.plan_at_release {
            let predicted = vec3(&plan["predicted_impact_ned_m"]);
            let _ = writeln!(
                out,
                "predicted impact   ({:.2}, {:.2}) m NE (predicted miss {:.2} m, CEP {:.2} m)",
                predicted[0],
                predicted[1],
                f64_of(&plan["predicted_miss_m"]),
                f64_of(&plan["predicted_cep_m"])
            );
        }
        let released_ns = truth["released_at_ns"].as_u64().unwrap_or(0);
        if let (Some(command_ns), true) = (flight.release_ns, released_ns > 0) {
            let _ = writeln!(
                out,
                "release command to payload off the hook: {:.0} ms (simulator truth)",
                released_ns.saturating_sub(command_ns) as f64 * 1e-6
            );
        }
        let last_carried = flight
            .uav_truth
            .iter()
            .rev()
            .find(|(ns, _)| *ns <= released_ns);
        if let (Some(plan), Some((_, at))) = (&flight.plan_at_release, last_carried) {
            let planned = vec3(&plan["release_point_ned_m"]);
            let _ = writeln!(
                out,
                "released at        ({:.2}, {:.2}) m NE, planned ({:.2}, {:.2})",
                at[0], at[1], planned[0], planned[1]
            );
        }
        let _ = writeln!(out, "\n**MISS DISTANCE {:.2} m**", f64_of(&truth["miss_m"]));
    }
    if !flight.refusals.is_empty() {
        let _ = writeln!(out, "\nRefusals (plans published while refusing):\n");
        for (why, n) in &flight.refusals {
            let _ = writeln!(out, "- {why}: {n}");
        }
    }
}

fn latency(out: &mut String, flight: &Flight) {
    let _ = writeln!(
        out,
        "\n## Latency\n\nFrom message stamps: a command counts once, the first that follows a \
         new observation; \"on the bus\" starts when the frame was published, \"capture\" at its \
         exposure (which adds the camera's own delay).\n\n| path | n | p50 ms | p95 ms | p99 ms | max ms |\n|---|---:|---:|---:|---:|---:|"
    );
    let from_capture: Vec<f64> = flight
        .commands
        .iter()
        .map(|(cmd, capture)| cmd.saturating_sub(*capture) as f64 * 1e-6)
        .collect();
    let from_bus: Vec<f64> = flight
        .commands
        .iter()
        .filter_map(|(cmd, capture)| {
            flight
                .frames
                .get(capture)
                .map(|(published, _)| (cmd, published))
        })
        .filter(|(_, published)| **published > 0)
        .map(|(cmd, published)| cmd.saturating_sub(*published) as f64 * 1e-6)
        .collect();
    let camera: Vec<f64> = flight
        .frames
        .iter()
        .filter(|(_, (published, _))| *published > 0)
        .map(|(capture, (published, _))| published.saturating_sub(*capture) as f64 * 1e-6)
        .collect();
    out.push_str(&latency_row("frame on the bus -> gimbal command", from_bus));
    out.push_str(&latency_row("capture -> gimbal command", from_capture));
    out.push_str(&latency_row("capture -> frame on the bus (camera)", camera));
}

/// Frames recorded against published, and the detector's share of them.
fn frames(out: &mut String, flight: &Flight) {
    let mut seqs = flight.frame_seqs.clone();
    seqs.sort_unstable();
    seqs.dedup();
    if let (Some(first), Some(last)) = (seqs.first(), seqs.last()) {
        let expected = last - first + 1;
        let _ = writeln!(
            out,
            "\nFrames: {} recorded of {expected} published ({} missing from the log).",
            seqs.len(),
            expected - seqs.len() as u64
        );
        let processed = flight
            .frames
            .keys()
            .filter(|stamp| flight.detected.contains(stamp))
            .count();
        let recorded = flight.frames.len();
        let _ = writeln!(
            out,
            "Detector: processed {processed} of the {recorded} recorded frames ({} skipped, {:.2}%).",
            recorded - processed,
            (recorded - processed) as f64 * 100.0 / recorded.max(1) as f64
        );
    }
}

/// Every topic's rate, the autopilot's answers, each service's last heartbeat and rejections.
fn topics_and_services(out: &mut String, flight: &Flight) {
    let _ = writeln!(
        out,
        "\n## Topics\n\n| topic | messages | rate Hz |\n|---|---:|---:|"
    );
    for (name, t) in &flight.topics {
        let span = t.last_ns.saturating_sub(t.first_ns) as f64 * 1e-9;
        let rate = if span > 0.0 {
            (t.count - 1) as f64 / span
        } else {
            f64::NAN
        };
        let _ = writeln!(out, "| {name} | {} | {rate:.1} |", t.count);
    }
    if !flight.acks.is_empty() {
        let _ = writeln!(
            out,
            "\n## Autopilot's answers\n\n| command | outcome | times |\n|---|---|---:|"
        );
        for ((what, outcome), n) in &flight.acks {
            let _ = writeln!(out, "| {what} | {outcome} | {n} |");
        }
    }
    let _ = writeln!(
        out,
        "\n## Services (last heartbeat)\n\n| service | state | received | published | rejected | stale | reason |\n|---|---|---:|---:|---:|---:|---|"
    );
    for (name, beat) in &flight.heartbeats {
        let c = &beat["counters"];
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            beat["state"].as_str().unwrap_or("?"),
            c["received"],
            c["published"],
            c["rejected"],
            c["stale"],
            beat["reason"].as_str().unwrap_or("")
        );
    }
    let rejections: Vec<String> = flight
        .heartbeats
        .iter()
        .flat_map(|(name, beat)| {
            beat["rejections"]
                .as_array()
                .into_iter()
                .flatten()
                .map(move |r| {
                    format!(
                        "- {name}: {} ({})",
                        r["reason"].as_str().unwrap_or("?"),
                        r["count"]
                    )
                })
        })
        .collect();
    if !rejections.is_empty() {
        let _ = writeln!(
            out,
            "\nRejected input by reason:\n\n{}",
            rejections.join("\n")
        );
    }
}

pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    let reader = LogReader::open(&args.log)?;
    let mut flight = Flight::default();
    let summary =
        reader.for_each(|topic, _log, publish, data| flight.record(topic, publish, data))?;
    flight.truncated = summary.truncated;
    let text = render(&flight, &args.log);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.log.with_extension("md"));
    std::fs::write(&out, &text).with_context(|| format!("cannot write {}", out.display()))?;
    print!("{text}");
    println!("\nreport written to {}", out.display());
    Ok(())
}
