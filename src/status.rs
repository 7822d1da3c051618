//! `trackdrop status`: the health table from another process, over Zenoh.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use trackdrop_bus::{recv_timeout, Transport};
use trackdrop_messages::{topics, Health, ServiceHealth, SupervisedState};

#[derive(clap::Args)]
pub struct StatusArgs {
    #[command(flatten)]
    link: trackdrop_ground::LinkArgs,
    /// Give up when no health table arrives within this time.
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
    /// Print the table as JSON.
    #[arg(long)]
    json: bool,
    /// Keep printing every table that arrives.
    #[arg(long)]
    watch: bool,
}

pub fn run(args: &StatusArgs) -> anyhow::Result<()> {
    let timeout = Duration::try_from_secs_f64(args.timeout_s)
        .with_context(|| format!("--timeout-s {}", args.timeout_s))?;
    let bus = trackdrop_ground::connect(&args.link.link())?;
    let mut health = bus.subscriber(topics::HEALTH)?;
    loop {
        let start = Instant::now();
        let Some(table) = recv_timeout(&bus, &mut health, timeout)? else {
            bail!(
                "no health table from vehicle `{}` at {} within {:.1} s: is `trackdrop run` up there?",
                args.link.vehicle,
                args.link.connect,
                start.elapsed().as_secs_f64()
            );
        };
        if args.json {
            println!("{}", serde_json::to_string(&table)?);
        } else {
            print!("{}", render(&table));
        }
        if !args.watch {
            return Ok(());
        }
    }
}

pub fn render(table: &Health) -> String {
    let mut out = format!(
        "{:<12} {:<11} {:<9} {:>7} {:>8} {:>9} {:>5} {:>8} {:>8} {:>8} {:>6}  {}\n",
        "SERVICE",
        "STATE",
        "REPORTED",
        "PID",
        "RESTARTS",
        "BEAT_MS",
        "EXIT",
        "IN",
        "OUT",
        "REJECTED",
        "STALE",
        "REASON"
    );
    for service in table.services.iter() {
        out += &row(service);
    }
    out
}

fn row(s: &ServiceHealth) -> String {
    let beat = if s.heartbeat_age_ns == u64::MAX {
        "-".to_owned()
    } else {
        (s.heartbeat_age_ns / 1_000_000).to_string()
    };
    let state = match s.state {
        SupervisedState::NotStarted => "not-started",
        SupervisedState::Running => "running",
        SupervisedState::BackingOff => "backing-off",
        SupervisedState::Stopped => "stopped",
        SupervisedState::GaveUp => "gave-up",
    };
    format!(
        "{:<12} {:<11} {:<9} {:>7} {:>8} {:>9} {:>5} {:>8} {:>8} {:>8} {:>6}  {}\n",
        s.name.as_str(),
        state,
        format!("{:?}", s.reported).to_lowercase(),
        s.pid,
        s.restarts,
        beat,
        s.last_exit_code,
        s.counters.received,
        s.counters.published,
        s.counters.rejected,
        s.counters.stale,
        s.reason.as_str()
    )
}
