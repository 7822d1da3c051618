//! The ground station: a Zenoh client of the vehicle's router that folds what the vehicle sends
//! into a [`Snapshot`] and serves it as a web dashboard (plan view, target and its covariance,
//! predicted impact and CEP, gimbal, service health, the planner's state and refusal), with
//! Authorize and Abort signed by the operator's key on this station. No internet needed: the
//! page and its script are embedded in the binary.

pub mod operator;
pub mod snapshot;
pub mod web;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use trackdrop_bus::zenoh::{ZenohBus, ZenohSettings};
use trackdrop_bus::{drain, ReceiveError, Subscriber, Transport};
use trackdrop_messages::{topics, Message};

pub use operator::{read_key, Operator};
pub use snapshot::Snapshot;

pub fn connect(endpoint: &str, vehicle: &str) -> anyhow::Result<ZenohBus> {
    let settings = ZenohSettings {
        mode: "client".into(),
        listen: vec![],
        connect: vec![endpoint.to_owned()],
        multicast_scouting: false,
    };
    let session = settings.open().with_context(|| {
        format!("cannot reach vehicle `{vehicle}` at {endpoint}: is `trackdrop run` up there?")
    })?;
    Ok(ZenohBus::new(session, vehicle))
}

/// [`connect`], trying again until `deadline`: the vehicle may still be starting.
pub fn connect_until(endpoint: &str, vehicle: &str, deadline: Instant) -> anyhow::Result<ZenohBus> {
    loop {
        match connect(endpoint, vehicle) {
            Ok(bus) => return Ok(bus),
            Err(e) if Instant::now() >= deadline => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(500)),
        }
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct GroundArgs {
    /// The vehicle's Zenoh router.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: String,
    #[arg(long, env = "TRACKDROP_VEHICLE", default_value = "uav1")]
    pub vehicle: String,
    /// Where the dashboard is served (keep it on loopback or a trusted network).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// The operator's private key (from `trackdrop keygen`); without it the page only watches.
    #[arg(long)]
    pub key: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub key_id: u32,
    /// How long an authorization from the page holds.
    #[arg(long, default_value_t = 120.0)]
    pub authorize_s: f64,
    /// Give up if the vehicle cannot be reached within this time.
    #[arg(long, default_value_t = 30.0)]
    pub connect_timeout_s: f64,
}

/// Applies every waiting message; one that does not decode is skipped (logged), and only a
/// broken session ends the station.
fn fold<M: Message, S: Subscriber<M>>(
    subscriber: &mut S,
    mut apply: impl FnMut(&M),
) -> Result<usize, ReceiveError> {
    let skip = |e: &ReceiveError| tracing::warn!(error = %e, "skipped a message");
    let applied = |m: M| {
        apply(&m);
        Ok::<_, ReceiveError>(())
    };
    drain(subscriber, applied, skip)
}

/// Folds every message the vehicle routes to the ground into the snapshot, until `stop`.
fn follow(
    bus: ZenohBus,
    snapshot: Arc<Mutex<Snapshot>>,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> anyhow::Result<()> {
    let mut uav = bus.subscriber(topics::UAV_STATE)?;
    let mut gimbal = bus.subscriber(topics::GIMBAL_STATE)?;
    let mut tracks = bus.subscriber(topics::TRACKS)?;
    let mut plans = bus.subscriber(topics::RELEASE_PLAN)?;
    let mut health = bus.subscriber(topics::HEALTH)?;
    let mut events = bus.subscriber(topics::SERVICE_EVENT)?;
    let mut truth = bus.subscriber(topics::SIM_TRUTH)?;
    let mut thumbnails = bus.subscriber(topics::CAMERA_THUMBNAIL)?;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let mut s = snapshot.lock().unwrap_or_else(|e| e.into_inner());
        fold(&mut uav, |m| s.uav(m))?;
        fold(&mut gimbal, |m| s.gimbal(m))?;
        fold(&mut tracks, |m| s.tracks(m))?;
        fold(&mut plans, |m| s.plan(m))?;
        fold(&mut health, |m| s.health(m))?;
        fold(&mut events, |m| s.event(m))?;
        fold(&mut truth, |m| s.truth(m))?;
        fold(&mut thumbnails, |m| s.thumbnail(m))?;
        drop(s);
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

pub fn run(args: &GroundArgs) -> anyhow::Result<()> {
    let key = args.key.as_deref().map(read_key).transpose()?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.connect_timeout_s);
    let bus = connect_until(&args.connect, &args.vehicle, deadline)?;
    let operator = key
        .map(|k| Operator::new(&bus, k, args.key_id, &args.vehicle))
        .transpose()?;
    if operator.is_none() {
        tracing::warn!("no --key: the dashboard watches but cannot authorize or abort");
    }
    let snapshot = Arc::new(Mutex::new(Snapshot::new(&args.vehicle)));
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let follower = {
        let (snapshot, stop) = (snapshot.clone(), stop.clone());
        std::thread::spawn(move || follow(bus, snapshot, stop))
    };
    let app = web::App {
        snapshot,
        operator: Arc::new(Mutex::new(operator)),
        authorize_s: args.authorize_s,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let listen = args.listen;
    let served = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .with_context(|| format!("cannot listen on {listen}"))?;
        println!("dashboard: http://{}/", listener.local_addr()?);
        axum::serve(listener, web::router(app))
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .context("the dashboard server failed")
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let followed = follower
        .join()
        .unwrap_or_else(|_| Err(anyhow::anyhow!("the follower thread panicked")));
    served.and(followed)
}
