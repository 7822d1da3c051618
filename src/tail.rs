//! `trackdrop tail TOPIC`: a topic the vehicle routes to the ground, as JSON lines, over Zenoh.

use std::time::{Duration, Instant};

use anyhow::bail;
use trackdrop_bus::zenoh::ZenohBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{visit_topic, Message, Topic, TopicVisitor};

#[derive(clap::Args)]
pub struct TailArgs {
    /// A message topic, e.g. `fusion/tracks` (docs/messages.md).
    topic: String,
    #[command(flatten)]
    link: trackdrop_ground::LinkArgs,
    /// Stop after this many messages (default: until Ctrl-C).
    #[arg(long)]
    count: Option<u64>,
    /// Give up when nothing arrives for this long.
    #[arg(long, default_value_t = 10.0)]
    timeout_s: f64,
}

struct Tail<'a> {
    bus: &'a ZenohBus,
    args: &'a TailArgs,
}

impl TopicVisitor for Tail<'_> {
    type Output = anyhow::Result<()>;
    fn visit<M: Message>(self, topic: Topic<M>) -> Self::Output {
        let mut subscriber = self.bus.subscriber(topic)?;
        let silence = Duration::from_secs_f64(self.args.timeout_s);
        let (mut printed, mut last) = (0u64, Instant::now());
        while self.args.count.is_none_or(|n| printed < n) {
            match subscriber.try_recv() {
                Ok(Some(message)) => {
                    println!("{}", serde_json::to_string(&message)?);
                    printed += 1;
                    last = Instant::now();
                }
                Ok(None) if last.elapsed() > silence => bail!(
                    "nothing on `{}` from `{}` for {:.0} s: is it routed to the ground (deploy/sil/gateway.toml)?",
                    topic.name(),
                    self.args.link.vehicle,
                    self.args.timeout_s
                ),
                Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) if e.is_bad_message() => eprintln!("skipped a message: {e}"),
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }
}

pub fn run(args: &TailArgs) -> anyhow::Result<()> {
    let bus = trackdrop_ground::connect(&args.link.link())?;
    visit_topic(&args.topic, Tail { bus: &bus, args })?
}
