use std::io::Write;
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use anyhow::Context;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings};
use trackdrop_bus::{FramePublisher, Publisher, Transport};
use trackdrop_messages::{topics, wire, FrameHeader, Header, Ping, PixelEncoding};
use trackdrop_runtime::{Clock, MonotonicClock};

use super::{Medium, Payload, Plan, END_SEQ, FRAME_HEIGHT, FRAME_WIDTH, SETTLE};

fn frame_header(seq: u64) -> FrameHeader {
    FrameHeader::packed(
        Header {
            seq,
            ..Default::default()
        },
        FRAME_WIDTH,
        FRAME_HEIGHT,
        PixelEncoding::Bgr8,
    )
}

/// Sends one message with sequence number `seq`, stamped as late as possible before it leaves.
trait Send {
    fn send(&mut self, seq: u64) -> anyhow::Result<()>;
}

struct OverTransport<T: Transport> {
    small: Option<T::Publisher<Ping>>,
    frame: Option<T::FramePublisher>,
}

impl<T: Transport> OverTransport<T> {
    fn open(bus: &T, payload: Payload) -> anyhow::Result<Self> {
        Ok(match payload {
            Payload::Small => Self {
                small: Some(bus.publisher(topics::PING)?),
                frame: None,
            },
            Payload::Frame => Self {
                small: None,
                frame: Some(
                    bus.frame_publisher(topics::CAMERA_FRAME, frame_header(0).payload_len()?)?,
                ),
            },
        })
    }
}

impl<T: Transport> Send for OverTransport<T> {
    fn send(&mut self, seq: u64) -> anyhow::Result<()> {
        if let Some(publisher) = &mut self.small {
            publisher.send(&ping(seq))?;
        }
        if let Some(publisher) = &mut self.frame {
            publisher.publish_with(frame_header(seq), |header, pixels| {
                pixels.fill(seq as u8);
                header.header.stamp_ns = MonotonicClock.now_ns();
            })?;
        }
        Ok(())
    }
}

fn ping(seq: u64) -> Ping {
    let now = MonotonicClock.now_ns();
    Ping {
        header: Header {
            stamp_ns: now,
            seq,
            ..Default::default()
        },
        origin_ns: now,
        origin_seq: seq,
    }
}

/// Length-prefixed wire encoding over a Unix stream socket.
struct OverUnixSocket {
    stream: UnixStream,
    payload: Payload,
    pixels: Vec<u8>,
}

impl Send for OverUnixSocket {
    fn send(&mut self, seq: u64) -> anyhow::Result<()> {
        let bytes = match self.payload {
            Payload::Small => wire::encode(&ping(seq))?,
            Payload::Frame => {
                let mut header = frame_header(seq);
                self.pixels.fill(seq as u8);
                header.header.stamp_ns = MonotonicClock.now_ns();
                wire::encode_frame(&header, &self.pixels)?
            }
        };
        self.stream.write_all(&(bytes.len() as u32).to_le_bytes())?;
        self.stream.write_all(&bytes)?;
        Ok(())
    }
}

/// Runs the plan; returns how many paced messages were sent.
pub fn send(
    medium: Medium,
    payload: Payload,
    vehicle: &str,
    address: &str,
    plan: Plan,
) -> anyhow::Result<u64> {
    match medium {
        Medium::Iceoryx2 => {
            let bus = IpcBus::open(vehicle, "bench-sender")?;
            drive(&mut OverTransport::open(&bus, payload)?, plan)
        }
        Medium::Zenoh => {
            let settings = ZenohSettings {
                listen: vec![],
                connect: vec![address.to_owned()],
                ..Default::default()
            };
            let bus = ZenohBus::new(settings.open()?, vehicle);
            let mut sender = OverTransport::open(&bus, payload)?;
            std::thread::sleep(SETTLE);
            drive(&mut sender, plan)
        }
        Medium::Unix => {
            let stream = UnixStream::connect(address)
                .with_context(|| format!("cannot connect to {address}"))?;
            let pixels = vec![0u8; frame_header(0).payload_len()?];
            drive(
                &mut OverUnixSocket {
                    stream,
                    payload,
                    pixels,
                },
                plan,
            )
        }
    }
}

fn drive(sender: &mut dyn Send, plan: Plan) -> anyhow::Result<u64> {
    let period = Duration::try_from_secs_f64(1.0 / plan.rate_hz)
        .with_context(|| format!("--rate-hz {} must be a positive rate", plan.rate_hz))?;
    let mut next = Instant::now();
    for seq in 0..plan.warmup + plan.messages {
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        next += period;
        sender.send(seq)?;
    }
    // Let the receiver take the last paced message before the burst can overflow its queue.
    std::thread::sleep(Duration::from_millis(50));
    let burst_start = plan.warmup + plan.messages;
    for seq in burst_start..burst_start + plan.burst {
        sender.send(seq)?;
    }
    // The end marker goes out a few times after a pause, in case a burst overflowed a queue;
    // once the receiver has it, it may be gone, so only the first must succeed.
    std::thread::sleep(Duration::from_millis(100));
    sender.send(END_SEQ)?;
    for _ in 0..2 {
        std::thread::sleep(Duration::from_millis(100));
        let _ = sender.send(END_SEQ);
    }
    Ok(plan.messages)
}
