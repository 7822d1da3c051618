//! The ground station's command line for the one decision that matters: `trackdrop authorize`
//! signs an authorization (or an abort) with the operator's Ed25519 key and sends it to the
//! vehicle over Zenoh; `--wait-impact` then follows the engagement to its end and prints the
//! planner's predicted impact next to the simulator's actual one. `trackdrop keygen` makes a
//! key and prints the public half for the planner's config.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use ed25519_dalek::SigningKey;
use trackdrop_bus::zenoh::ZenohBus;
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, OperatorAction, PayloadPhase, PlannerState, ReleasePlan, TrackStatus,
};

#[derive(clap::Args)]
pub struct AuthorizeArgs {
    /// The operator's private key: 32 bytes as hex (from `trackdrop keygen`).
    #[arg(long)]
    key: PathBuf,
    #[arg(long, default_value_t = 1)]
    key_id: u32,
    /// The track to authorize, or `auto` for the vehicle's primary confirmed track.
    #[arg(long, default_value = "auto")]
    track: String,
    /// How long the authorization holds.
    #[arg(long, default_value_t = 120.0)]
    expires_s: f64,
    /// Withdraw every authorization instead.
    #[arg(long)]
    abort: bool,
    /// After authorizing, follow the engagement until the payload lands (SIL: needs the
    /// simulator's truth routed to the ground) and print the outcome.
    #[arg(long)]
    wait_impact: bool,
    /// With --wait-impact: if the vehicle loses the target and re-acquires it as a new track,
    /// authorize that one too (the demo's stand-in for an operator who keeps watching).
    #[arg(long, requires = "wait_impact")]
    follow: bool,
    #[arg(long, default_value_t = 90.0)]
    timeout_s: f64,
    #[command(flatten)]
    link: trackdrop_ground::LinkArgs,
}

pub fn keygen(out: &PathBuf) -> anyhow::Result<()> {
    let mut seed = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut seed))
        .context("cannot read /dev/urandom")?;
    let key = SigningKey::from_bytes(&seed);
    std::fs::write(out, hex::encode(seed))
        .with_context(|| format!("cannot write {}", out.display()))?;
    println!(
        "public_key_hex = \"{}\"",
        hex::encode(key.verifying_key().to_bytes())
    );
    Ok(())
}

pub fn run(args: &AuthorizeArgs) -> anyhow::Result<()> {
    let key = trackdrop_ground::read_key(&args.key)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout_s);
    let bus = trackdrop_ground::connect_until(&args.link.link(), deadline)?;
    let mut tracks = bus.subscriber(topics::TRACKS)?;
    let track_id = match (args.abort, args.track.as_str()) {
        (true, _) => 0,
        (false, "auto") => {
            println!(
                "waiting for a confirmed primary track from `{}`...",
                args.link.vehicle
            );
            loop {
                if Instant::now() > deadline {
                    bail!("no confirmed primary track within {} s", args.timeout_s);
                }
                match tracks.try_recv()? {
                    Some(t) => {
                        if let Some(p) = t.primary().filter(|p| p.status == TrackStatus::Confirmed)
                        {
                            let [n, e, _] = p.position_ned_m;
                            println!(
                                "track {} confirmed at ({n:.1}, {e:.1}) m after {} hits",
                                p.id, p.hits
                            );
                            break p.id;
                        }
                    }
                    None => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        }
        (false, id) => id
            .parse()
            .with_context(|| format!("--track {id} is not a number or `auto`"))?,
    };
    let mut operator = Operator::new(&bus, key, args)?;
    operator.send(track_id)?;
    if args.wait_impact && !args.abort {
        wait_impact(&bus, &mut operator, &mut tracks, track_id, deadline)?;
    }
    Ok(())
}

/// The station's operator, printing what it sent.
struct Operator<'a> {
    inner: trackdrop_ground::Operator,
    args: &'a AuthorizeArgs,
}

impl<'a> Operator<'a> {
    fn new(bus: &ZenohBus, key: SigningKey, args: &'a AuthorizeArgs) -> anyhow::Result<Self> {
        Ok(Self {
            inner: trackdrop_ground::Operator::new(bus, key, args.key_id, &args.link.vehicle)?,
            args,
        })
    }

    fn send(&mut self, track_id: u32) -> anyhow::Result<()> {
        let args = self.args;
        let action = if args.abort {
            OperatorAction::Abort
        } else {
            OperatorAction::Authorize
        };
        self.inner.send(action, track_id, args.expires_s)?;
        println!(
            "{} sent for track {track_id}, valid {:.0} s",
            if args.abort { "abort" } else { "authorization" },
            args.expires_s
        );
        Ok(())
    }
}

fn wait_impact(
    bus: &ZenohBus,
    operator: &mut Operator,
    tracks: &mut <ZenohBus as Transport>::Subscriber<trackdrop_messages::Tracks>,
    mut authorized: u32,
    deadline: Instant,
) -> anyhow::Result<()> {
    let mut plans = bus.subscriber(topics::RELEASE_PLAN)?;
    let mut truth = bus.subscriber(topics::SIM_TRUTH)?;
    let mut last_plan: Option<ReleasePlan> = None;
    let mut released: Option<ReleasePlan> = None;
    let mut said = None;
    while Instant::now() < deadline {
        let mut idle = true;
        while let Some(plan) = plans.try_recv()? {
            idle = false;
            if said != Some((plan.state, plan.refusal)) {
                let why = if plan.refusal == Default::default() {
                    String::new()
                } else {
                    format!(" ({:?})", plan.refusal)
                };
                println!(
                    "planner: {:?}{why}; release in {:.2} s, predicted miss {:.2} m, CEP50 {:.2} m",
                    plan.state, plan.time_to_release_s, plan.predicted_miss_m, plan.predicted_cep_m
                );
                said = Some((plan.state, plan.refusal));
            }
            if plan.state == PlannerState::Released && released.is_none() {
                released = last_plan.or(Some(plan));
            }
            last_plan = Some(plan);
        }
        while let Some(t) = tracks.try_recv()? {
            let Some(p) = t.primary().filter(|p| p.status == TrackStatus::Confirmed) else {
                continue;
            };
            if p.id != authorized {
                println!(
                    "the vehicle's primary track is now {} (authorized: {authorized})",
                    p.id
                );
                if operator.args.follow {
                    operator.send(p.id)?;
                    authorized = p.id;
                }
            }
        }
        while let Some(t) = truth.try_recv()? {
            idle = false;
            if t.payload == PayloadPhase::Landed {
                let [pn, pe, _] = released.map_or([f64::NAN; 3], |p| p.predicted_impact_ned_m);
                let [an, ae, _] = t.payload_ned_m;
                let [tn, te, _] = t.target_at_impact_ned_m;
                println!("predicted impact  ({pn:.2}, {pe:.2}) m (north, east)");
                println!("actual impact     ({an:.2}, {ae:.2}) m");
                println!("target at impact  ({tn:.2}, {te:.2}) m");
                println!("MISS DISTANCE     {:.2} m", t.miss_m);
                return Ok(());
            }
        }
        if idle {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    bail!("the payload did not land before the timeout")
}

#[derive(clap::Args)]
pub struct AbortArgs {
    /// The operator's private key (from `trackdrop keygen`).
    #[arg(long)]
    key: PathBuf,
    #[arg(long, default_value_t = 1)]
    key_id: u32,
    #[command(flatten)]
    link: trackdrop_ground::LinkArgs,
}

/// `trackdrop abort`: withdraws every authorization on the vehicle at once. Abort always wins.
pub fn abort(args: &AbortArgs) -> anyhow::Result<()> {
    let key = trackdrop_ground::read_key(&args.key)?;
    let bus = trackdrop_ground::connect(&args.link.link())?;
    let mut operator = trackdrop_ground::Operator::new(&bus, key, args.key_id, &args.link.vehicle)?;
    let command = operator.send(OperatorAction::Abort, 0, 10.0)?;
    // Zenoh delivers in the background: give it a moment before the session closes.
    std::thread::sleep(Duration::from_millis(300));
    println!(
        "abort sent to `{}` (nonce {})",
        args.link.vehicle, command.nonce
    );
    Ok(())
}
