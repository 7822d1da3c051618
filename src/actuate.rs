//! `trackdrop actuate`: drive the gimbal, fly a setpoint or fire the gripper by hand, to bench-test
//! an airframe before any camera works. On the vehicle's own bus only (iceoryx2): the gateway
//! never takes these topics from the ground. Gimbal and guidance are refused while the planner
//! is engaged, and the gimbal service yields while `actuate gimbal` drives; a release needs
//! the operator's signature, like a flight's, and a disarmed vehicle (the planner checks both).
//! Each prints what the autopilot acknowledged and what the vehicle did.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::{recv_timeout, Subscriber, Transport};
use trackdrop_messages::BENCH_GIMBAL;
use trackdrop_messages::{
    topics, BenchTakeover, CommandAck, GimbalMode, GimbalRateCommand, GimbalState,
    GuidanceSetpoint, Heartbeat, Message, Name, OperatorAction, OperatorCommand, PayloadState,
    PayloadStatus, PlannerState, ReleasePlan, SetpointKind, Topic, UavState, VehicleStatus,
};
use trackdrop_runtime::{unix_ms, Clock, MonotonicClock, Outbox, SharedCounters};

#[derive(clap::Args)]
pub struct ActuateArgs {
    /// The vehicle whose bus to use (the deploy file's `vehicle`).
    #[arg(long, env = "TRACKDROP_VEHICLE", default_value = "uav1")]
    vehicle: String,
    #[command(subcommand)]
    what: Actuation,
}

#[derive(clap::Subcommand)]
enum Actuation {
    /// Turn the gimbal at joint rates (rad/s; tilt positive raises the axis toward the nose).
    Gimbal {
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        yaw_rate: f64,
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        tilt_rate: f64,
        /// How long: "2s", "500ms".
        #[arg(long = "for", default_value = "2s", value_parser = duration)]
        duration: Duration,
    },
    /// Fly at a velocity, north, east, down in m/s ("2,0,0"), in the autopilot's guided mode.
    Guidance {
        #[arg(long, value_parser = ned, allow_negative_numbers = true)]
        velocity: [f64; 3],
        #[arg(long = "for", default_value = "2s", value_parser = duration)]
        duration: Duration,
    },
    /// Open the gripper, on the ground, with the operator's key.
    Release {
        #[arg(long)]
        key: PathBuf,
        /// Which configured operator key it is.
        #[arg(long, default_value_t = 1)]
        key_id: u32,
        /// How long to wait for the payload to be let go.
        #[arg(long, default_value = "5s", value_parser = duration)]
        timeout: Duration,
    },
}

fn duration(text: &str) -> Result<Duration, String> {
    let (number, scale) = match text.strip_suffix("ms") {
        Some(ms) => (ms, 1e-3),
        None => (text.strip_suffix('s').unwrap_or(text), 1.0),
    };
    number
        .trim()
        .parse::<f64>()
        .ok()
        .and_then(|v| Duration::try_from_secs_f64(v * scale).ok())
        .filter(|d| !d.is_zero() && d.as_secs() <= 60)
        .ok_or_else(|| format!("`{text}`: a duration of up to 60 s, like 2s or 500ms"))
}

fn ned(text: &str) -> Result<[f64; 3], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{text}`: {e}"))?;
    match values.as_slice() {
        [n, e, d] if values.iter().all(|v| v.is_finite() && v.abs() <= 15.0) => Ok([*n, *e, *d]),
        _ => Err(format!(
            "`{text}`: three numbers N,E,D in m/s, each within 15"
        )),
    }
}

/// The latest of a topic, kept as it arrives.
struct Latest<M: Message> {
    subscriber: <IpcBus as Transport>::Subscriber<M>,
    last: Option<M>,
}

impl<M: Message> Latest<M> {
    fn new(bus: &IpcBus, topic: Topic<M>) -> anyhow::Result<Self> {
        Ok(Self {
            subscriber: bus.subscriber(topic)?,
            last: None,
        })
    }

    /// Every new message, in order; the last is kept.
    fn poll(&mut self) -> Vec<M> {
        let mut new = Vec::new();
        while let Ok(Some(m)) = self.subscriber.try_recv() {
            new.push(m);
        }
        if let Some(m) = new.last() {
            self.last = Some(*m);
        }
        new
    }
}

/// Why the stack is not free for a bench command, if it is not.
pub fn engaged(vehicle: &VehicleStatus, plan: Option<&ReleasePlan>) -> Option<&'static str> {
    if vehicle.engaged {
        return Some("the planner's guidance is flying the vehicle");
    }
    match plan.map(|p| p.state) {
        Some(PlannerState::Approaching | PlannerState::Armed) => {
            Some("the planner is engaged on a target")
        }
        _ => None,
    }
}

struct Bench {
    name: String,
    bus: IpcBus,
    takeovers: Outbox<<IpcBus as Transport>::Publisher<BenchTakeover>, BenchTakeover>,
    vehicle: Latest<VehicleStatus>,
    plans: Latest<ReleasePlan>,
    acks: Latest<CommandAck>,
    seen_acks: Vec<CommandAck>,
}

/// How long a service waits for the next renewal of a takeover before it takes back its work.
const TAKEOVER_GRACE: Duration = Duration::from_millis(500);

fn now_ns() -> u64 {
    MonotonicClock.now_ns()
}

fn outbox<M: Message>(
    bus: &IpcBus,
    topic: Topic<M>,
) -> anyhow::Result<Outbox<<IpcBus as Transport>::Publisher<M>, M>> {
    Ok(Outbox::new(
        bus.publisher(topic)?,
        Name::new("actuate")?,
        SharedCounters::default(),
    ))
}

impl Bench {
    fn open(vehicle: &str) -> anyhow::Result<Self> {
        let bus = IpcBus::open(vehicle, "actuate")
            .with_context(|| format!("cannot open vehicle `{vehicle}`'s bus"))?;
        Ok(Self {
            takeovers: outbox(&bus, topics::BENCH_TAKEOVER)?,
            name: vehicle.to_owned(),
            vehicle: Latest::new(&bus, topics::VEHICLE_STATUS)?,
            plans: Latest::new(&bus, topics::RELEASE_PLAN)?,
            acks: Latest::new(&bus, topics::COMMAND_ACK)?,
            seen_acks: Vec::new(),
            bus,
        })
    }

    fn poll(&mut self) {
        self.vehicle.poll();
        self.plans.poll();
        let acks = self.acks.poll();
        self.seen_acks.extend(acks);
    }

    /// The vehicle's status, once the bridge has published one (it does once a second).
    fn status(&mut self) -> anyhow::Result<VehicleStatus> {
        self.poll();
        if self.vehicle.last.is_none() {
            let first = recv_timeout(
                &self.bus,
                &mut self.vehicle.subscriber,
                Duration::from_secs(3),
            )?;
            self.vehicle.last = first;
            self.poll();
        }
        self.vehicle.last.context(
            "no vehicle status on the bus in 3 s: is the stack (`trackdrop run`) up, with the autopilot bridge talking to the autopilot?",
        )
    }

    fn refuse_if_engaged(&mut self) -> anyhow::Result<()> {
        let status = self.status()?;
        if let Some(why) = engaged(&status, self.plans.last.as_ref()) {
            bail!("refused: {why}");
        }
        Ok(())
    }

    /// Says `what` is driven from here for a little longer: renewed at every step, so that a
    /// bench command that dies hands the service its work back within `TAKEOVER_GRACE`.
    fn hold(&mut self, what: &str) -> anyhow::Result<()> {
        self.take_over(what, now_ns() + TAKEOVER_GRACE.as_nanos() as u64)
    }

    fn take_over(&mut self, what: &str, until_ns: u64) -> anyhow::Result<()> {
        let takeover = BenchTakeover {
            what: Name::new(what)?,
            until_ns,
            ..Default::default()
        };
        self.takeovers.publish(now_ns(), takeover)?;
        Ok(())
    }

    /// Waits (at most `timeout`) for an answer to `what` after the first `seen` answers: one
    /// that comes only after the bench command ends would be missed.
    fn await_ack(&mut self, seen: usize, what: &str, timeout: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + timeout;
        self.poll();
        while !self.seen_acks[seen.min(self.seen_acks.len())..]
            .iter()
            .any(|a| a.what.as_str() == what)
        {
            let left = deadline.saturating_duration_since(Instant::now());
            match recv_timeout(&self.bus, &mut self.acks.subscriber, left)? {
                Some(ack) => self.seen_acks.push(ack),
                None => break,
            }
        }
        Ok(())
    }

    /// The autopilot's answers to the commands whose names start with one of `relevant`.
    fn print_acks(&self, relevant: &[&str]) {
        let acks: Vec<&CommandAck> = self
            .seen_acks
            .iter()
            .filter(|a| relevant.iter().any(|r| a.what.as_str().starts_with(r)))
            .collect();
        if acks.is_empty() {
            println!("the autopilot acknowledged nothing of it in that time");
        }
        for ack in acks {
            println!(
                "autopilot: {} -> {:?} ({} sent)",
                ack.what, ack.outcome, ack.attempts
            );
        }
    }
}

/// Calls `step` every `period` for `duration`.
fn every(
    period: Duration,
    duration: Duration,
    mut step: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let start = Instant::now();
    while start.elapsed() < duration {
        step()?;
        std::thread::sleep(period);
    }
    Ok(())
}

fn gimbal(
    bench: &mut Bench,
    yaw_rate: f64,
    tilt_rate: f64,
    duration: Duration,
) -> anyhow::Result<()> {
    bench.refuse_if_engaged()?;
    let mut states = Latest::<GimbalState>::new(&bench.bus, topics::GIMBAL_STATE)?;
    let mut commands = outbox(&bench.bus, topics::GIMBAL_RATE_COMMAND)?;
    let hold = GimbalRateCommand {
        mode: GimbalMode::Hold,
        ..Default::default()
    };
    // Released first, so that the bench's own rates take the gimbal manager's control afresh
    // and the autopilot's answer to that is the bench's to print.
    bench.hold(BENCH_GIMBAL)?;
    commands.publish(now_ns(), hold)?;
    let half = Instant::now() + duration / 2;
    let mut measured = Vec::new();
    every(Duration::from_millis(50), duration, || {
        bench.hold(BENCH_GIMBAL)?;
        commands.publish(
            now_ns(),
            GimbalRateCommand {
                mode: GimbalMode::Track,
                yaw_rate_rad_s: yaw_rate,
                tilt_rate_rad_s: tilt_rate,
                ..Default::default()
            },
        )?;
        bench.poll();
        let new = states.poll();
        if Instant::now() >= half {
            measured.extend(new.iter().map(|g| (g.yaw_rate_rad_s, g.tilt_rate_rad_s)));
        }
        Ok(())
    })?;
    let before_end = bench.seen_acks.len();
    commands.publish(now_ns(), hold)?;
    bench.take_over(BENCH_GIMBAL, now_ns())?;
    bench.await_ack(before_end, "give the gimbal back", Duration::from_secs(1))?;
    bench.print_acks(&["take the gimbal", "give the gimbal"]);
    if measured.is_empty() {
        bail!("no gimbal state from the bridge while the gimbal was driven");
    }
    let n = measured.len() as f64;
    let (yaw, tilt) = measured
        .iter()
        .fold((0.0, 0.0), |(a, b), (y, t)| (a + y / n, b + t / n));
    println!(
        "gimbal: yaw {yaw:+.3} rad/s (asked {yaw_rate:+.3}), tilt {tilt:+.3} rad/s (asked {tilt_rate:+.3}), over the last {:.1} s",
        duration.as_secs_f64() / 2.0
    );
    Ok(())
}

fn guidance(bench: &mut Bench, velocity: [f64; 3], duration: Duration) -> anyhow::Result<()> {
    bench.refuse_if_engaged()?;
    let mut uav = Latest::<UavState>::new(&bench.bus, topics::UAV_STATE)?;
    let mut setpoints = outbox(&bench.bus, topics::GUIDANCE_SETPOINT)?;
    let setpoint = |v: [f64; 3]| GuidanceSetpoint {
        kind: SetpointKind::Velocity,
        velocity_ned_m_s: v,
        yaw_rad: f64::NAN,
        ..Default::default()
    };
    let mut fastest = 0.0f64;
    every(Duration::from_millis(100), duration, || {
        bench.hold("guidance")?;
        setpoints.publish(now_ns(), setpoint(velocity))?;
        bench.poll();
        for u in uav.poll() {
            fastest = fastest.max(u.velocity_ned_m_s.iter().map(|v| v * v).sum::<f64>().sqrt());
        }
        Ok(())
    })?;
    // Stop where it is rather than coast on the last setpoint.
    setpoints.publish(now_ns(), setpoint([0.0; 3]))?;
    bench.poll();
    uav.poll();
    bench.print_acks(&["set "]);
    let Some(reached) = uav.last else {
        bail!("no UAV state from the bridge while the setpoint was flown");
    };
    let [n, e, d] = reached.velocity_ned_m_s;
    println!(
        "guidance: velocity at the end ({n:+.2}, {e:+.2}, {d:+.2}) m/s NED (asked {:?}), fastest {fastest:.2} m/s",
        velocity
    );
    Ok(())
}

/// The bench releases a planner heartbeat says it refused, and the reason of the last kind;
/// `(0, None)` for another service's heartbeat.
fn bench_refusals(beat: &Heartbeat) -> (u64, Option<String>) {
    if beat.header.source.as_str() != "planner" {
        return (0, None);
    }
    beat.rejections
        .iter()
        .filter(|r| r.reason.as_str().starts_with("bench release refused"))
        .fold((0, None), |(count, _), r| {
            (count + r.count, Some(r.reason.as_str().to_owned()))
        })
}

/// How many bench releases the planner has refused since it started, from its next heartbeat
/// (which also says it is up).
fn planner_refusals_so_far(
    bench: &Bench,
    beats: &mut Latest<Heartbeat>,
    timeout: Duration,
) -> anyhow::Result<u64> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match recv_timeout(&bench.bus, &mut beats.subscriber, left)? {
            Some(beat) if beat.header.source.as_str() == "planner" => {
                return Ok(bench_refusals(&beat).0)
            }
            Some(_) => {}
            None => {
                bail!("no heartbeat from the planner within {timeout:?}: is the stack running?")
            }
        }
    }
}

fn release(
    bench: &mut Bench,
    key: &std::path::Path,
    key_id: u32,
    timeout: Duration,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(key)
        .with_context(|| format!("cannot read the operator key {}", key.display()))?;
    let signing = trackdrop_authorization::signing_key_from_hex(&text)
        .with_context(|| format!("{} is not an operator key (64 hex digits)", key.display()))?;
    let status = bench.status()?;
    if status.armed {
        bail!("refused: the vehicle is armed (a bench release is for the ground, disarmed)");
    }
    let mut payloads = Latest::<PayloadStatus>::new(&bench.bus, topics::PAYLOAD)?;
    let mut beats = Latest::<Heartbeat>::new(&bench.bus, topics::HEARTBEAT)?;
    // The planner's heartbeats count its refusals since it started: only a count above the one
    // before this command is a refusal of it.
    let refused_before = planner_refusals_so_far(bench, &mut beats, timeout)?;
    let command = trackdrop_authorization::sign(
        &signing,
        key_id,
        &bench.name,
        OperatorCommand {
            action: OperatorAction::BenchRelease,
            nonce: unix_ms(),
            expires_unix_ms: unix_ms() + 10_000,
            ..Default::default()
        },
    );
    // Kept open until the answer: a publisher that goes away takes its unread samples along.
    let mut requests = outbox(&bench.bus, topics::BENCH_RELEASE)?;
    let sent = now_ns();
    requests.publish(sent, command)?;
    println!("bench release signed with key {key_id} and sent to the planner");
    let start = Instant::now();
    let mut planner_refusal = None;
    while start.elapsed() < timeout {
        bench.poll();
        for beat in beats.poll() {
            if let (count, Some(why)) = bench_refusals(&beat) {
                if count > refused_before {
                    planner_refusal = Some(why);
                }
            }
        }
        // Every status since the last look, not only the newest: on a loaded machine the
        // release's may be followed by another before this loop comes round.
        for p in payloads
            .poll()
            .into_iter()
            .filter(|p| p.requested_ns >= sent)
        {
            if p.state == PayloadState::Released {
                bench.print_acks(&["release"]);
                println!(
                    "payload: released ({:?}), {:.0} ms after the command, acknowledged {:?} after {:.0} ms",
                    p.evidence,
                    p.released_ns.saturating_sub(p.requested_ns) as f64 * 1e-6,
                    p.outcome,
                    p.answered_ns.saturating_sub(p.requested_ns) as f64 * 1e-6,
                );
                return Ok(());
            }
            if p.state == PayloadState::ReleaseFailed {
                bench.print_acks(&["release"]);
                bail!("the autopilot did not release: {:?}", p.outcome);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    bench.print_acks(&["release"]);
    match (planner_refusal, payloads.last) {
        (Some(why), _) => bail!("refused by the planner: {why}"),
        (None, Some(p)) if p.requested_ns >= sent => {
            bail!("no release within {timeout:?}: the payload is {:?}", p.state)
        }
        _ => bail!("no release within {timeout:?}: the planner sent none (is the key configured in its `operators`?)"),
    }
}

pub fn run(args: &ActuateArgs) -> anyhow::Result<()> {
    let mut bench = Bench::open(&args.vehicle)?;
    match &args.what {
        Actuation::Gimbal {
            yaw_rate,
            tilt_rate,
            duration,
        } => gimbal(&mut bench, *yaw_rate, *tilt_rate, *duration),
        Actuation::Guidance { velocity, duration } => guidance(&mut bench, *velocity, *duration),
        Actuation::Release {
            key,
            key_id,
            timeout,
        } => release(&mut bench, key, *key_id, *timeout),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_and_velocities_parse_or_say_why() {
        assert_eq!(duration("2s"), Ok(Duration::from_secs(2)));
        assert_eq!(duration("500ms"), Ok(Duration::from_millis(500)));
        assert_eq!(duration("1.5"), Ok(Duration::from_millis(1500)));
        assert!(duration("0s").is_err() && duration("2 min").is_err() && duration("90s").is_err());
        assert_eq!(ned("2,0,-0.5"), Ok([2.0, 0.0, -0.5]));
        assert!(ned("2,0").is_err() && ned("30,0,0").is_err() && ned("nan,0,0").is_err());
    }

    #[test]
    fn an_engaged_planner_keeps_the_bench_off() {
        let free = VehicleStatus::default();
        assert_eq!(engaged(&free, None), None);
        let flying = VehicleStatus {
            engaged: true,
            ..Default::default()
        };
        assert!(engaged(&flying, None).is_some());
        let armed_plan = ReleasePlan {
            state: PlannerState::Armed,
            ..Default::default()
        };
        assert!(engaged(&free, Some(&armed_plan)).is_some());
        let idle = ReleasePlan::default();
        assert_eq!(engaged(&free, Some(&idle)), None);
    }
}
