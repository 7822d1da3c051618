//! `trackdrop replay LOG.mcap`: a flight log back onto the vehicle's bus, every message with
//! its recorded header, at the recorded pace (`--speed 1`), faster, or as fast as it goes
//! (`--speed 0`), so fusion and the planner can be re-run on a flight. `--check-fusion` instead
//! re-runs the fusion service's tracker offline on the log's observations, with the log's own
//! timing, and checks that every recorded track message comes out bit for bit.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{Publisher, Transport};
use trackdrop_fusion::messages::{observation, tracks_message};
use trackdrop_fusion::tracker::Tracker;
use trackdrop_fusion::FusionConfig;
use trackdrop_messages::{topics, visit_topic, Message, Observation, Topic, TopicVisitor, Tracks};
use trackdrop_record::{decode, LogReader};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The MCAP log (from the recorder service).
    pub log: PathBuf,
    /// The vehicle whose bus the messages go onto.
    #[arg(long, default_value = "uav1")]
    pub vehicle: String,
    /// 1: as recorded; 2: twice as fast; 0: as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Only these topics (default: every message topic in the log).
    #[arg(long)]
    pub topic: Vec<String>,
    /// Re-run fusion offline on the log's observations and compare with its recorded tracks.
    #[arg(long)]
    pub check_fusion: bool,
    /// The fusion service's config in that flight (default: the service's defaults).
    #[arg(long)]
    pub fusion_config: Option<PathBuf>,
}

/// Decodes a record as its topic's type and publishes it unchanged.
trait Replay {
    fn send(&mut self, json: &[u8]) -> anyhow::Result<()>;
}

struct ReplayOf<P, M> {
    publisher: P,
    _message: std::marker::PhantomData<M>,
}

impl<M: Message, P: Publisher<M>> Replay for ReplayOf<P, M> {
    fn send(&mut self, json: &[u8]) -> anyhow::Result<()> {
        let message: M = decode(json).with_context(|| format!("a {} record", M::TYPE_NAME))?;
        Ok(self.publisher.send(&message)?)
    }
}

struct Open<'a>(&'a IpcBus);

impl TopicVisitor for Open<'_> {
    type Output = anyhow::Result<Box<dyn Replay>>;
    fn visit<M: Message>(self, topic: Topic<M>) -> Self::Output {
        Ok(Box::new(ReplayOf::<_, M> {
            publisher: self.0.publisher(topic)?,
            _message: std::marker::PhantomData,
        }))
    }
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let reader = LogReader::open(&args.log)?;
    if args.check_fusion {
        return check_fusion(&reader, args);
    }
    if !(args.speed.is_finite() && args.speed >= 0.0) {
        bail!("--speed must be 0 (as fast as possible) or positive");
    }
    let mut records = Vec::new();
    let summary = reader.for_each(|topic, log_ns, _, data| {
        let wanted = args.topic.is_empty() || args.topic.iter().any(|t| t == topic);
        if wanted {
            records.push((topic.to_owned(), log_ns, data.to_vec()));
        }
    })?;
    if let Some(why) = summary.truncated {
        eprintln!("the log ends early ({why}); replaying what it holds");
    }
    let bus = IpcBus::open(&args.vehicle, "replay")?;
    let mut out: BTreeMap<String, Option<Box<dyn Replay>>> = BTreeMap::new();
    let (mut sent, mut skipped, mut failed) = (0u64, 0u64, 0u64);
    let first_ns = records.first().map_or(0, |r| r.1);
    let start = Instant::now();
    for (topic, log_ns, json) in &records {
        let replay = out
            .entry(topic.clone())
            // Frames and images are the camera's, not messages: they are not replayed.
            .or_insert_with(|| {
                visit_topic(topic, Open(&bus))
                    .ok()
                    .transpose()
                    .ok()
                    .flatten()
            });
        let Some(replay) = replay else {
            skipped += 1;
            continue;
        };
        if args.speed > 0.0 {
            let due =
                Duration::from_secs_f64(log_ns.saturating_sub(first_ns) as f64 * 1e-9 / args.speed);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        match replay.send(json) {
            Ok(()) => sent += 1,
            Err(e) => {
                failed += 1;
                eprintln!(
                    "skipped a record on {topic}: {}",
                    trackdrop_runtime::one_line(e.as_ref())
                );
            }
        }
    }
    // A publisher's samples leave with its process: give subscribers time to take the last.
    std::thread::sleep(Duration::from_millis(200));
    println!(
        "replayed {sent} messages onto `{}` in {:.1} s ({skipped} frame and image records not replayed, {failed} undecodable)",
        args.vehicle,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn check_fusion(reader: &LogReader, args: &ReplayArgs) -> anyhow::Result<()> {
    let config: FusionConfig = trackdrop_runtime::load_config(args.fusion_config.as_deref())
        .map_err(anyhow::Error::msg)?;
    let mut observations: Vec<Observation> = Vec::new();
    let mut recorded: Vec<Tracks> = Vec::new();
    let mut undecodable = 0;
    reader.for_each(|topic, _, _, json| {
        if topic == topics::OBSERVATIONS.name() {
            match decode(json) {
                Ok(o) => observations.push(o),
                Err(_) => undecodable += 1,
            }
        } else if topic == topics::TRACKS.name() {
            match decode(json) {
                Ok(t) => recorded.push(t),
                Err(_) => undecodable += 1,
            }
        }
    })?;
    // In the order the geolocator published and fusion published.
    observations.sort_by_key(|o| o.header.seq);
    recorded.sort_by_key(|t| t.header.seq);
    if observations.first().is_some_and(|o| o.header.seq != 0) {
        bail!("the log misses the flight's first observations: fusion's inputs are incomplete");
    }
    let spec = config.spec(trackdrop_runtime::read_text)?;
    let mut tracker = Tracker::new(config.tracker, spec);
    let mut taken = 0u64;
    let (mut same, mut checked) = (0usize, 0usize);
    let mut first_difference = None;
    for message in &recorded {
        if message.observations_taken < taken {
            println!("fusion restarted after {checked} track messages; checked up to there");
            break;
        }
        while taken < message.observations_taken {
            let Some(o) = observations.get(taken as usize) else {
                bail!(
                    "the log holds {} observations, a track message counts {}",
                    observations.len(),
                    message.observations_taken
                );
            };
            tracker.observe(&observation(o));
            taken += 1;
        }
        let now = message.header.stamp_ns;
        tracker.maintain(now);
        let again = Tracks {
            header: message.header,
            ..tracks_message(&tracker, now, taken)
        };
        checked += 1;
        // Compared as JSON text: exact for every finite float, and NaN equals NaN.
        if serde_json::to_string(&again)? == serde_json::to_string(message)? {
            same += 1;
        } else if first_difference.is_none() {
            first_difference = Some((message.header.seq, again, *message));
        }
    }
    println!(
        "fusion re-run on {taken} observations: {same} of {checked} recorded track messages reproduced bit for bit ({undecodable} undecodable records)"
    );
    if let Some((seq, again, recorded)) = first_difference {
        bail!("track message {seq} differs:\n  recorded {recorded:?}\n  re-run   {again:?}");
    }
    if checked == 0 {
        bail!("the log holds no track messages");
    }
    Ok(())
}
