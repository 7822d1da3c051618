//! `trackdrop bench bus`: one hop between two processes, for a 640x480x3 frame and a 64-byte
//! message, over iceoryx2, Zenoh on loopback and a Unix socket with the wire encoding, in one
//! run. The sender and the receiver share `CLOCK_MONOTONIC`, so the receiver measures one-way
//! latency directly: from just before the send (after the frame is written) to the moment the
//! receiving process holds the message. The receiver either blocks until the transport wakes it
//! (`event`, as services run) or spins on a non-blocking receive (`poll`, which leaves out the
//! operating system's wake-up and shows the transport's own cost).

mod peer;
mod sender;
mod stats;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

pub use stats::{nearest_rank, Row, Summary};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Medium {
    Iceoryx2,
    Zenoh,
    Unix,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Receive {
    /// Block until the transport's event wakes the receiver.
    Event,
    /// Spin on a non-blocking receive.
    Poll,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Payload {
    /// 640x480 BGR8, 921,600 bytes, sent as a frame.
    Frame,
    /// A 64-byte `Ping`.
    Small,
}

/// The sequence numbers of one run: warm-up, paced latency samples, an unpaced burst.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, clap::Args)]
pub struct Plan {
    /// Messages before measuring (connection set-up, page faults).
    #[arg(long, default_value_t = 100)]
    pub warmup: u64,
    /// Paced messages whose latency is measured.
    #[arg(long, default_value_t = 1000)]
    pub messages: u64,
    /// Rate of the paced messages.
    #[arg(long, default_value_t = 500.0)]
    pub rate_hz: f64,
    /// Unpaced messages for the throughput figure.
    #[arg(long, default_value_t = 1000)]
    pub burst: u64,
}

/// Marks the end of a run.
pub const END_SEQ: u64 = u64::MAX;
pub const FRAME_WIDTH: u32 = 640;
pub const FRAME_HEIGHT: u32 = 480;

impl Plan {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 100_000.0,
            "--rate-hz {} must be in (0, 100000]",
            self.rate_hz
        );
        anyhow::ensure!(self.messages > 0, "--messages must be at least 1");
        Ok(())
    }

    pub fn is_latency_sample(&self, seq: u64) -> bool {
        (self.warmup..self.warmup + self.messages).contains(&seq)
    }

    pub fn is_burst(&self, seq: u64) -> bool {
        (self.warmup + self.messages..self.warmup + self.messages + self.burst).contains(&seq)
    }
}

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Latency and throughput of one hop over iceoryx2, Zenoh and a Unix socket.
    Bus {
        #[command(flatten)]
        plan: Plan,
        /// Transports to measure (default: all three).
        #[arg(long, value_delimiter = ',')]
        transports: Vec<Medium>,
        /// How the receiver waits (default: both).
        #[arg(long, value_delimiter = ',')]
        receive: Vec<Receive>,
        /// Print the rows as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The receiving side of `bench bus`, started by it.
    #[command(hide = true)]
    Peer {
        #[arg(long)]
        medium: Medium,
        #[arg(long)]
        payload: Payload,
        #[arg(long)]
        receive: Receive,
        #[arg(long)]
        vehicle: String,
        /// Zenoh endpoint or Unix socket path.
        #[arg(long)]
        address: String,
        #[command(flatten)]
        plan: Plan,
    },
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Bus {
            plan,
            transports,
            receive,
            json,
        } => {
            let transports = if transports.is_empty() {
                vec![Medium::Iceoryx2, Medium::Zenoh, Medium::Unix]
            } else {
                transports
            };
            plan.validate()?;
            let modes = if receive.is_empty() {
                vec![Receive::Event, Receive::Poll]
            } else {
                receive
            };
            let mut rows = Vec::new();
            for mode in modes {
                for &medium in &transports {
                    for payload in [Payload::Frame, Payload::Small] {
                        eprintln!("measuring {medium:?} {payload:?} ({mode:?}) ...");
                        rows.push(measure(medium, payload, mode, plan)?);
                    }
                }
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", stats::table(&rows));
            }
            Ok(())
        }
        BenchCommand::Peer {
            medium,
            payload,
            receive,
            vehicle,
            address,
            plan,
        } => {
            let summary = peer::receive(medium, payload, receive, &vehicle, &address, plan)?;
            println!("{}", serde_json::to_string(&summary)?);
            Ok(())
        }
    }
}

fn measure(medium: Medium, payload: Payload, mode: Receive, plan: Plan) -> anyhow::Result<Row> {
    let vehicle = format!("bench-{}", std::process::id());
    let address = match medium {
        Medium::Zenoh => format!("tcp/127.0.0.1:{}", free_port()?),
        _ => std::env::temp_dir()
            .join(format!("trackdrop-bench-{}.sock", std::process::id()))
            .display()
            .to_string(),
    };
    let mut child = Command::new(std::env::current_exe()?)
        .args([
            "bench",
            "peer",
            "--vehicle",
            &vehicle,
            "--address",
            &address,
        ])
        .args([
            "--medium",
            value_name(medium)?.as_str(),
            "--payload",
            value_name(payload)?.as_str(),
            "--receive",
            value_name(mode)?.as_str(),
        ])
        .args([
            "--warmup",
            &plan.warmup.to_string(),
            "--messages",
            &plan.messages.to_string(),
        ])
        .args([
            "--rate-hz",
            &plan.rate_hz.to_string(),
            "--burst",
            &plan.burst.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start the receiving process")?;
    let mut lines = BufReader::new(child.stdout.take().expect("piped")).lines();
    let ready = lines.next().transpose()?.unwrap_or_default();
    if ready != "ready" {
        let _ = child.kill();
        bail!("the receiving process did not get ready (said `{ready}`)");
    }
    let sent = sender::send(medium, payload, &vehicle, &address, plan);
    let summary = lines.next().transpose()?.unwrap_or_default();
    let status = child.wait()?;
    let sent = sent?;
    if !status.success() {
        bail!("the receiving process failed ({status})");
    }
    let summary: Summary =
        serde_json::from_str(&summary).with_context(|| format!("bad summary `{summary}`"))?;
    Ok(Row::new(medium, payload, mode, plan, sent, summary))
}

fn value_name(value: impl clap::ValueEnum) -> anyhow::Result<String> {
    Ok(value
        .to_possible_value()
        .context("value has a name")?
        .get_name()
        .to_owned())
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Lets a Zenoh subscription reach the sender before measured messages go out.
pub const SETTLE: Duration = Duration::from_millis(500);
