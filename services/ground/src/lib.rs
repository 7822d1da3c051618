//! The ground station: a Zenoh client of each vehicle's router that folds what the vehicle
//! sends into a [`Snapshot`] and serves it as a web dashboard (plan view, target and its
//! covariance, predicted impact and CEP, gimbal, service health, the planner's state and
//! refusal), with Authorize and Abort signed by the operator's key on this station. No internet
//! needed: the page and its script are embedded in the binary.

pub mod certs;
mod error;
pub mod link;
pub mod live;
pub mod operator;
pub mod snapshot;
pub mod station;
pub mod web;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use ed25519_dalek::SigningKey;
use trackdrop_bus::zenoh::ZenohBus;
use trackdrop_bus::{drain, ReceiveError, Subscriber, Transport};
use trackdrop_messages::{topics, Message, Topic};
use trackdrop_runtime::{ConfigError, ServiceConfig};

pub use error::GroundError;
pub use link::{connect, connect_until, LinkArgs, VehicleLink};
pub use operator::{read_key, Operator};
pub use snapshot::{Link, Snapshot};
pub use station::{FoxgloveListen, StationConfig, VehicleEntry};

use live::{Live, LiveVehicle};

#[derive(Debug, Clone, clap::Args)]
pub struct GroundArgs {
    /// The station file: the dashboard's address and every vehicle to follow, with its link
    /// and operator key (deploy/ground.toml). Without it, one vehicle from the flags below.
    #[arg(long, conflicts_with_all = ["key", "key_id", "connect", "tls_ca", "tls_cert", "tls_key"])]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub link: LinkArgs,
    /// Where the dashboard is served (keep it on loopback or a trusted network) [default:
    /// the station file's `listen`, else 127.0.0.1:8080].
    #[arg(long)]
    pub listen: Option<SocketAddr>,
    /// The operator's private key (from `trackdrop keygen`); without it the page only watches.
    #[arg(long)]
    pub key: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub key_id: u32,
    /// How long an authorization from the page holds [default: 120].
    #[arg(long)]
    pub authorize_s: Option<f64>,
    /// Where Foxglove live is served (its WebSocket protocol; `off` for none) [default: the
    /// station file's `foxglove`, else 127.0.0.1:8765, Foxglove's own default].
    #[arg(long, value_name = "HOST:PORT|off")]
    pub foxglove: Option<FoxgloveListen>,
}

impl GroundArgs {
    /// The station these arguments describe: the file's, or one vehicle from the flags.
    pub fn station(&self) -> Result<StationConfig, ConfigError> {
        let mut station = match &self.config {
            Some(path) => StationConfig::load(path)?,
            None => {
                let link = self.link.link();
                StationConfig {
                    listen: ([127, 0, 0, 1], 8080).into(),
                    authorize_s: 120.0,
                    foxglove: StationConfig::default().foxglove,
                    vehicles: vec![VehicleEntry {
                        name: link.vehicle,
                        connect: link.connect,
                        tls: link.tls,
                        key: self.key.clone(),
                        key_id: self.key_id,
                    }],
                }
            }
        };
        station.listen = self.listen.unwrap_or(station.listen);
        station.authorize_s = self.authorize_s.unwrap_or(station.authorize_s);
        station.foxglove = self.foxglove.unwrap_or(station.foxglove);
        station.validate().map_err(|source| ConfigError::Invalid {
            path: self.config.clone(),
            source,
        })?;
        Ok(station)
    }
}

/// Applies every waiting message of `topic` (and shows it live); one that does not decode is
/// skipped (logged), and only a broken session ends the follow.
fn fold<M: Message, S: Subscriber<M>>(
    subscriber: &mut S,
    topic: Topic<M>,
    live: &mut Option<LiveVehicle>,
    mut apply: impl FnMut(&M),
) -> Result<usize, ReceiveError> {
    let skip = |e: &ReceiveError| tracing::warn!(error = %e, "skipped a message");
    let applied = |m: M| {
        apply(&m);
        if let Some(live) = live.as_mut() {
            live.message(topic.name(), &m);
        }
        Ok::<_, ReceiveError>(())
    };
    drain(subscriber, applied, skip)
}

/// Folds every message the vehicle routes to the ground into its snapshot (and Foxglove
/// live), until `stop`.
fn follow(
    bus: &ZenohBus,
    vehicle: &Vehicle,
    live: &mut Option<LiveVehicle>,
    stop: &AtomicBool,
) -> Result<(), GroundError> {
    use topics::*;
    let mut uav = bus.subscriber(UAV_STATE)?;
    let mut gimbal = bus.subscriber(GIMBAL_STATE)?;
    let mut tracks = bus.subscriber(TRACKS)?;
    let mut plans = bus.subscriber(RELEASE_PLAN)?;
    let mut statuses = bus.subscriber(VEHICLE_STATUS)?;
    let mut payloads = bus.subscriber(PAYLOAD)?;
    let mut health = bus.subscriber(HEALTH)?;
    let mut events = bus.subscriber(SERVICE_EVENT)?;
    let mut truth = bus.subscriber(SIM_TRUTH)?;
    let mut thumbnails = bus.subscriber(CAMERA_THUMBNAIL)?;
    let mut log = bus.subscriber(LOG)?;
    let mut detections = bus.subscriber(DETECTIONS)?;
    while !stop.load(Ordering::Relaxed) {
        if let Some(live) = live.as_mut() {
            live.ask_setup(bus);
        }
        let mut s = vehicle.snapshot();
        let applied = fold(&mut uav, UAV_STATE, live, |m| s.uav(m))?
            + fold(&mut gimbal, GIMBAL_STATE, live, |m| s.gimbal(m))?
            + fold(&mut tracks, TRACKS, live, |m| s.tracks(m))?
            + fold(&mut plans, RELEASE_PLAN, live, |m| s.plan(m))?
            + fold(&mut statuses, VEHICLE_STATUS, live, |m| s.vehicle_status(m))?
            + fold(&mut payloads, PAYLOAD, live, |m| s.payload(m))?
            + fold(&mut health, HEALTH, live, |m| s.health(m))?
            + fold(&mut events, SERVICE_EVENT, live, |m| s.event(m))?
            + fold(&mut truth, SIM_TRUTH, live, |m| s.truth(m))?
            + fold(&mut thumbnails, CAMERA_THUMBNAIL, live, |m| s.thumbnail(m))?
            // The page has neither; Foxglove's Log and Image panels show them.
            + fold(&mut log, LOG, live, |_| ())?
            + fold(&mut detections, DETECTIONS, live, |_| ())?;
        drop(s);
        if applied > 0 {
            *vehicle.heard.lock().unwrap_or_else(|e| e.into_inner()) = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// What the station holds for one vehicle: what it has seen, and the operator who signs for it
/// (there once the link is up).
pub struct Vehicle {
    pub name: String,
    seen: Mutex<Snapshot>,
    pub operator: Mutex<Option<Operator>>,
    pub has_key: bool,
    /// When the station last heard anything from it: Zenoh keeps a session "connected" for a
    /// while after the radio is gone, so silence is what tells.
    pub heard: Mutex<Option<Instant>>,
}

impl Vehicle {
    /// What the station has seen of it (a panicked holder leaves it as it was: still shown).
    pub fn snapshot(&self) -> MutexGuard<'_, Snapshot> {
        self.seen.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn silent_s(&self) -> Option<f64> {
        let heard = *self.heard.lock().unwrap_or_else(|e| e.into_inner());
        heard.map(|at| at.elapsed().as_secs_f64())
    }

    fn set_link(&self, link: Link) {
        self.snapshot().link = link;
    }
}

const RETRY: Duration = Duration::from_secs(2);

/// One vehicle's side of the station, until `stop`: connect (again and again: a vehicle may be
/// off, or out of radio range), then follow. One vehicle's trouble never stops the others.
fn serve_vehicle(
    vehicle: &Vehicle,
    link: &VehicleLink,
    key: Option<(SigningKey, u32)>,
    mut live: Option<LiveVehicle>,
    stop: &AtomicBool,
) {
    let mut last_error = String::new();
    while !stop.load(Ordering::Relaxed) {
        let bus = match connect(link) {
            Ok(bus) => bus,
            Err(e) => {
                let error = trackdrop_runtime::one_line(&e);
                if error != last_error {
                    tracing::warn!(vehicle = %link.vehicle, "{error} (trying again every {} s)", RETRY.as_secs());
                    last_error.clone_from(&error);
                }
                vehicle.set_link(Link::Unreachable { error });
                std::thread::sleep(RETRY);
                continue;
            }
        };
        last_error.clear();
        if let Some((key, key_id)) = &key {
            match Operator::new(&bus, key.clone(), *key_id, &link.vehicle) {
                Ok(op) => *vehicle.operator.lock().unwrap_or_else(|e| e.into_inner()) = Some(op),
                Err(e) => tracing::error!(vehicle = %link.vehicle, "no operator: {e}"),
            }
        }
        tracing::info!(vehicle = %link.vehicle, endpoints = %link.endpoints(), "connected");
        vehicle.set_link(Link::Connected);
        if let Err(e) = follow(&bus, vehicle, &mut live, stop) {
            let error = trackdrop_runtime::one_line(&e);
            tracing::warn!(vehicle = %link.vehicle, "lost the vehicle: {error}");
            vehicle.set_link(Link::Unreachable { error });
            *vehicle.operator.lock().unwrap_or_else(|e| e.into_inner()) = None;
            std::thread::sleep(RETRY);
        }
    }
}

pub fn run(args: &GroundArgs) -> Result<(), GroundError> {
    let station = args.station()?;
    // Every key is read before any thread starts: a bad key file stops the station at once.
    let keys = station
        .vehicles
        .iter()
        .map(|entry| entry.key.as_deref().map(read_key).transpose())
        .collect::<Result<Vec<_>, _>>()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(GroundError::Runtime)?;
    // The dashboard is the station's job; Foxglove live is a view beside it, and a port
    // already taken costs only that view.
    let live = match station.foxglove {
        FoxgloveListen::Off => None,
        FoxgloveListen::On(listen) => match runtime.block_on(Live::start(listen)) {
            Ok(live) => {
                println!("foxglove: ws://{}", live.address);
                Some(live)
            }
            Err(e) => {
                tracing::error!("{e}; the dashboard goes on without it");
                None
            }
        },
    };
    let stop = Arc::new(AtomicBool::new(false));
    let mut vehicles = Vec::new();
    let mut followers = Vec::new();
    for (entry, key) in station.vehicles.iter().zip(keys) {
        if key.is_none() {
            tracing::warn!(vehicle = %entry.name, "no key: the dashboard watches this vehicle but cannot authorize or abort");
        }
        let link = entry.link();
        let vehicle = Arc::new(Vehicle {
            name: entry.name.clone(),
            seen: Mutex::new(Snapshot::new(&entry.name, &link.endpoints())),
            operator: Mutex::new(None),
            has_key: key.is_some(),
            heard: Mutex::new(None),
        });
        // The geofence and the camera come from the vehicle once connected (`ask_setup`).
        let shown = live.as_ref().map(|l| l.vehicle(&entry.name));
        let (follower, stop, key) = (
            vehicle.clone(),
            stop.clone(),
            key.map(|k| (k, entry.key_id)),
        );
        followers.push(std::thread::spawn(move || {
            serve_vehicle(&follower, &link, key, shown, &stop)
        }));
        vehicles.push(vehicle);
    }
    let app = web::App {
        vehicles: Arc::new(vehicles),
        authorize_s: station.authorize_s,
    };
    let listen = station.listen;
    let served = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .map_err(|source| GroundError::Listen { listen, source })?;
        let address = listener.local_addr().map_err(GroundError::Serve)?;
        println!("dashboard: http://{address}/");
        axum::serve(listener, web::router(app))
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .map_err(GroundError::Serve)
    });
    stop.store(true, Ordering::Relaxed);
    for follower in followers {
        if follower.join().is_err() {
            tracing::error!("a vehicle's follower thread panicked");
        }
    }
    served
}
