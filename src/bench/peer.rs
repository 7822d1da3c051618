use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::{Duration, Instant};

use anyhow::Context;
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings};
use trackdrop_bus::{FrameSubscriber, Subscriber, Transport};
use trackdrop_messages::{topics, wire, FrameHeader, Ping};
use trackdrop_runtime::{Clock, MonotonicClock};

use super::{Medium, Payload, Plan, Receive, Summary, END_SEQ};

/// Gives up when nothing arrives for this long.
const IDLE: Duration = Duration::from_secs(5);

/// What arrived: its sequence number and send stamp, and whether its pixels were intact.
struct Arrival {
    seq: u64,
    stamp_ns: u64,
    received_ns: u64,
    intact: bool,
}

fn frame_arrival(header: &FrameHeader, pixels: &[u8]) -> Arrival {
    let expected = header.header.seq as u8;
    Arrival {
        seq: header.header.seq,
        stamp_ns: header.header.stamp_ns,
        received_ns: MonotonicClock.now_ns(),
        intact: pixels.first() == Some(&expected) && pixels.last() == Some(&expected),
    }
}

fn ping_arrival(ping: &Ping) -> Arrival {
    Arrival {
        seq: ping.header.seq,
        stamp_ns: ping.header.stamp_ns,
        received_ns: MonotonicClock.now_ns(),
        intact: true,
    }
}

struct Tally {
    plan: Plan,
    summary: Summary,
}

impl Tally {
    /// Returns false once the end marker arrived.
    fn record(&mut self, arrival: Arrival) -> bool {
        let now = arrival.received_ns;
        if arrival.seq == END_SEQ {
            return false;
        }
        if !arrival.intact {
            self.summary.corrupt += 1;
        }
        if self.plan.is_latency_sample(arrival.seq) {
            self.summary
                .latencies_ns
                .push(now.saturating_sub(arrival.stamp_ns));
        } else if self.plan.is_burst(arrival.seq) {
            if self.summary.burst_received == 0 {
                self.summary.burst_first_ns = now;
            }
            self.summary.burst_received += 1;
            self.summary.burst_last_ns = now;
        }
        true
    }
}

fn ready() -> anyhow::Result<()> {
    let mut out = std::io::stdout();
    writeln!(out, "ready")?;
    out.flush()?;
    Ok(())
}

pub fn receive(
    medium: Medium,
    payload: Payload,
    mode: Receive,
    vehicle: &str,
    address: &str,
    plan: Plan,
) -> anyhow::Result<Summary> {
    let mut tally = Tally {
        plan,
        summary: Summary::default(),
    };
    match medium {
        Medium::Iceoryx2 => over_transport(
            &IpcBus::open(vehicle, "bench-receiver")?,
            payload,
            mode,
            &mut tally,
        )?,
        Medium::Zenoh => {
            let settings = ZenohSettings {
                listen: vec![address.to_owned()],
                ..Default::default()
            };
            let bus = ZenohBus::new(settings.open()?, vehicle);
            over_transport(&bus, payload, mode, &mut tally)?
        }
        Medium::Unix => over_unix_socket(address, payload, mode, &mut tally)?,
    }
    Ok(tally.summary)
}

fn over_transport<T: Transport>(
    bus: &T,
    payload: Payload,
    mode: Receive,
    tally: &mut Tally,
) -> anyhow::Result<()> {
    let mut small = match payload {
        Payload::Small => Some(bus.subscriber(topics::PING)?),
        Payload::Frame => None,
    };
    let mut frames = match payload {
        Payload::Frame => Some(bus.frame_subscriber(topics::CAMERA_FRAME)?),
        Payload::Small => None,
    };
    ready()?;
    let mut last = Instant::now();
    loop {
        let mut arrivals = Vec::new();
        if let Some(subscriber) = &mut small {
            while let Some(ping) = subscriber.try_recv()? {
                arrivals.push(ping_arrival(&ping));
            }
        }
        if let Some(subscriber) = &mut frames {
            while let Some(arrival) = subscriber.try_recv_with(frame_arrival)? {
                arrivals.push(arrival);
            }
        }
        if !arrivals.is_empty() {
            last = Instant::now();
        }
        for arrival in arrivals {
            if !tally.record(arrival) {
                return Ok(());
            }
        }
        if last.elapsed() > IDLE {
            return Ok(());
        }
        match mode {
            Receive::Poll => std::hint::spin_loop(),
            Receive::Event => {
                let waker = match (&small, &frames) {
                    (Some(s), _) => s.waker(),
                    (_, Some(f)) => f.waker(),
                    _ => unreachable!("one subscriber is open"),
                };
                bus.wait_any(&[waker], Duration::from_millis(100))?;
            }
        }
    }
}

/// Fills `buffer` from the socket; false at the end of the stream. In poll mode the socket is
/// non-blocking and this spins.
fn read_exact(stream: &mut UnixStream, buffer: &mut [u8]) -> anyhow::Result<bool> {
    let mut filled = 0;
    while filled < buffer.len() {
        match stream.read(&mut buffer[filled..]) {
            Ok(0) => return Ok(false),
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::hint::spin_loop(),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(true)
}

/// `accept` with a deadline, so that a sender that died before connecting cannot hang us.
fn accept_within(listener: &UnixListener, timeout: Duration) -> anyhow::Result<UnixStream> {
    listener.set_nonblocking(true)?;
    let deadline = Instant::now() + timeout;
    loop {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false)?;
                return Ok(stream);
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock && Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => return Err(e).context("no sender connected"),
        }
    }
}

fn over_unix_socket(
    path: &str,
    payload: Payload,
    mode: Receive,
    tally: &mut Tally,
) -> anyhow::Result<()> {
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path).with_context(|| format!("cannot bind {path}"))?;
    ready()?;
    let mut stream = accept_within(&listener, IDLE)?;
    let _ = std::fs::remove_file(path);
    stream.set_nonblocking(mode == Receive::Poll)?;
    let mut buffer = Vec::new();
    loop {
        let mut len = [0u8; 4];
        if !read_exact(&mut stream, &mut len)? {
            return Ok(());
        }
        buffer.resize(u32::from_le_bytes(len) as usize, 0);
        if !read_exact(&mut stream, &mut buffer)? {
            return Ok(());
        }
        let arrival = match payload {
            Payload::Small => ping_arrival(&wire::decode::<Ping>(&buffer)?),
            Payload::Frame => {
                let (header, pixels) = wire::decode_frame(&buffer)?;
                header.check_payload(pixels)?;
                frame_arrival(&header, pixels)
            }
        };
        if !tally.record(arrival) {
            return Ok(());
        }
    }
}
