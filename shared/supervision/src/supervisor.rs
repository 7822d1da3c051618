//! The supervisor's loop: start in order, reap exits, watch heartbeats, restart per policy,
//! publish health and events, and stop every child on the way out.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use trackdrop_bus::ipc::IpcBus;
use trackdrop_bus::zenoh::{ZenohBus, ZenohPublisher};
use trackdrop_bus::{Subscriber, Transport};
use trackdrop_messages::{
    topics, EventKind, FixedStr, Health, Heartbeat, Name, ServiceEvent, ServiceHealth,
    ServiceState, SupervisedState,
};
use trackdrop_runtime::{
    init_logging, MonotonicClock, Outbox, RunError, ServiceNode, StopFlag, EXIT_CONFIG,
    EXIT_FAILURE, EXIT_UNAVAILABLE,
};

use crate::child::{check_config, exit_of, resolve_binary, signal, spawn};
use crate::liveness::silent_too_long;
use crate::policy::{Decision, Exit, RestartTracker};
use crate::{DeployFile, ServiceSpec};

/// Exits are noticed within this time, as the loop reaps on every turn.
const TICK: Duration = Duration::from_millis(20);
const MS: u64 = 1_000_000;

enum Phase {
    /// Waiting to be started at `at_ns` (first start or after a backoff).
    Pending { at_ns: u64 },
    Running {
        child: std::process::Child,
        started_ns: u64,
        /// SIGKILLed for missing heartbeats; reaped on a later turn, never waited for, since a
        /// process stuck in the kernel (a hung camera driver) may take its time to die.
        hung: bool,
    },
    /// Not restarted: its policy says so, or it restarted too often.
    Down { gave_up: bool },
}

struct Supervised {
    spec: ServiceSpec,
    binary: PathBuf,
    tracker: RestartTracker,
    phase: Phase,
    starts: u32,
    last_exit_code: i32,
    /// Last heartbeat from the running instance, and when it arrived.
    heartbeat: Option<(u64, Heartbeat)>,
    heartbeat_timeout_ns: u64,
    startup_timeout_ns: u64,
}

impl Supervised {
    fn pid(&self) -> Option<u32> {
        match &self.phase {
            Phase::Running { child, .. } => Some(child.id()),
            _ => None,
        }
    }

    fn health(&self, now_ns: u64) -> ServiceHealth {
        let state = match self.phase {
            Phase::Pending { .. } if self.starts == 0 => SupervisedState::NotStarted,
            Phase::Pending { .. } => SupervisedState::BackingOff,
            Phase::Running { .. } => SupervisedState::Running,
            Phase::Down { gave_up: false } => SupervisedState::Stopped,
            Phase::Down { gave_up: true } => SupervisedState::GaveUp,
        };
        let (age, reported, counters, reason) = match &self.heartbeat {
            Some((at, beat)) => (
                now_ns.saturating_sub(*at),
                beat.state,
                beat.counters,
                beat.reason,
            ),
            None => (
                u64::MAX,
                ServiceState::Starting,
                Default::default(),
                Default::default(),
            ),
        };
        ServiceHealth {
            name: Name::truncated(&self.spec.name),
            state,
            reported,
            pid: self.pid().unwrap_or(0),
            restarts: self.starts.saturating_sub(1),
            heartbeat_age_ns: age,
            last_exit_code: self.last_exit_code,
            counters,
            reason,
        }
    }
}

/// Health and events also go over Zenoh when the deploy file asks for it.
struct GroundLink {
    _bus: ZenohBus,
    health: Outbox<ZenohPublisher<Health>, Health>,
    events: Outbox<ZenohPublisher<ServiceEvent>, ServiceEvent>,
}

pub struct Supervisor<T: Transport> {
    node: ServiceNode<T>,
    vehicle: String,
    heartbeats: T::Subscriber<Heartbeat>,
    health: Outbox<T::Publisher<Health>, Health>,
    events: Outbox<T::Publisher<ServiceEvent>, ServiceEvent>,
    ground: Option<GroundLink>,
    services: Vec<Supervised>,
    health_period_ns: u64,
    next_health_ns: u64,
    stop_grace: Duration,
    /// Each service given up on, and why: the run then ends in failure.
    given_up: Vec<String>,
}

impl<T: Transport> Supervisor<T> {
    pub fn new(node: ServiceNode<T>, deploy: &DeployFile) -> Result<Self, RunError> {
        let now = node.now_ns();
        let services = deploy
            .services
            .iter()
            .map(|spec| {
                let binary = resolve_binary(&spec.binary)
                    .map_err(|e| RunError::Failed(format!("service `{}`: {e}", spec.name)))?;
                Ok(Supervised {
                    binary,
                    tracker: RestartTracker::new(spec),
                    phase: Phase::Pending { at_ns: now },
                    starts: 0,
                    last_exit_code: 0,
                    heartbeat: None,
                    heartbeat_timeout_ns: spec
                        .heartbeat_timeout_ms
                        .unwrap_or(deploy.supervisor.heartbeat_timeout_ms)
                        * MS,
                    startup_timeout_ns: deploy.supervisor.startup_timeout_ms * MS,
                    spec: spec.clone(),
                })
            })
            .collect::<Result<Vec<_>, RunError>>()?;
        let ground = match &deploy.supervisor.zenoh {
            Some(settings) => {
                let bus = ZenohBus::new(settings.open()?, &deploy.vehicle);
                let counters = node.counters().clone();
                Some(GroundLink {
                    health: Outbox::new(
                        bus.publisher(topics::HEALTH)?,
                        node.name(),
                        counters.clone(),
                    ),
                    events: Outbox::new(
                        bus.publisher(topics::SERVICE_EVENT)?,
                        node.name(),
                        counters,
                    ),
                    _bus: bus,
                })
            }
            None => None,
        };
        Ok(Self {
            heartbeats: node.subscriber(topics::HEARTBEAT)?,
            health: node.outbox(topics::HEALTH)?,
            events: node.outbox(topics::SERVICE_EVENT)?,
            vehicle: deploy.vehicle.clone(),
            ground,
            services,
            health_period_ns: deploy.supervisor.health_period_ms * MS,
            next_health_ns: now,
            stop_grace: Duration::from_millis(deploy.supervisor.stop_grace_ms),
            given_up: Vec::new(),
            node,
        })
    }

    /// Supervises until the stop flag is raised, then stops every service. A service given up on
    /// makes the run a failure that names it, though the others ran on.
    pub fn run(mut self) -> Result<(), RunError> {
        self.node.set_state(ServiceState::Running)?;
        let result = self.supervise();
        self.shutdown();
        result?;
        if self.given_up.is_empty() {
            Ok(())
        } else {
            Err(RunError::Failed(format!(
                "gave up on {}",
                self.given_up.join("; ")
            )))
        }
    }

    fn supervise(&mut self) -> Result<(), RunError> {
        while !self.node.should_stop() {
            let now = self.node.now_ns();
            self.receive_heartbeats(now)?;
            for i in 0..self.services.len() {
                self.reap(i, now)?;
                self.check_heartbeat(i, now);
                self.start_if_due(i, now);
            }
            if now >= self.next_health_ns {
                self.publish_health(now);
                self.next_health_ns = now + self.health_period_ns;
            }
            self.node.keep_alive()?;
            self.node.wait(&[self.heartbeats.waker()], TICK)?;
        }
        Ok(())
    }

    fn receive_heartbeats(&mut self, now: u64) -> Result<(), RunError> {
        let services = &mut self.services;
        self.node.drain(&mut self.heartbeats, |beat| {
            // Beats of a predecessor still in flight after a restart carry the old pid.
            if let Some(service) = services
                .iter_mut()
                .find(|s| s.spec.name == beat.header.source.as_str() && s.pid() == Some(beat.pid))
            {
                service.heartbeat = Some((now, beat));
            }
        })?;
        Ok(())
    }

    fn reap(&mut self, i: usize, now: u64) -> Result<(), RunError> {
        let service = &mut self.services[i];
        let Phase::Running {
            child,
            started_ns,
            hung,
        } = &mut service.phase
        else {
            return Ok(());
        };
        let status = match child.try_wait() {
            Ok(Some(status)) => status,
            Ok(None) => return Ok(()),
            Err(e) => {
                return Err(RunError::Failed(format!(
                    "cannot wait for `{}`: {e}",
                    service.spec.name
                )))
            }
        };
        let exit = if *hung { Exit::Hung } else { exit_of(status) };
        let (ran_for, pid) = (now.saturating_sub(*started_ns), child.id());
        self.on_exit(i, exit, pid, now, ran_for, "");
        Ok(())
    }

    fn check_heartbeat(&mut self, i: usize, now: u64) {
        let service = &mut self.services[i];
        let Phase::Running {
            child,
            started_ns,
            hung: hung @ false,
        } = &mut service.phase
        else {
            return;
        };
        let last_heartbeat_ns = service.heartbeat.map(|(at, _)| at);
        let limits = (service.heartbeat_timeout_ns, service.startup_timeout_ns);
        let Some(silent_ns) = silent_too_long(*started_ns, last_heartbeat_ns, now, limits) else {
            return;
        };
        let pid = child.id();
        signal(pid, libc::SIGKILL);
        *hung = true;
        let detail = match last_heartbeat_ns {
            Some(_) => format!("no heartbeat for {} ms", silent_ns / MS),
            None => format!("no first heartbeat {} ms after its start", silent_ns / MS),
        };
        tracing::warn!(service = %service.spec.name, pid, %detail, "killing a hung service");
        self.event(i, EventKind::HeartbeatMissed, pid, 0, &detail);
    }

    /// Decides what follows an exit; `why`, if given, says more than the exit itself.
    fn on_exit(&mut self, i: usize, exit: Exit, pid: u32, now: u64, ran_for: u64, why: &str) {
        let service = &mut self.services[i];
        service.last_exit_code = exit.as_code();
        service.heartbeat = None;
        let decision = service.tracker.on_exit(exit, now, ran_for);
        tracing::warn!(service = %service.spec.name, pid, ?exit, ?decision, "service exited");
        let cause = if why.is_empty() {
            format!("{exit:?}")
        } else {
            why.to_owned()
        };
        let (phase, kind, detail) = match decision {
            Decision::RestartAt { at_ns } => (
                Phase::Pending { at_ns },
                EventKind::Exited,
                format!("{cause}; restart in {} ms", at_ns.saturating_sub(now) / MS),
            ),
            Decision::Stay { reason } => (
                Phase::Down { gave_up: false },
                EventKind::Stopped,
                format!("{cause}; {reason}"),
            ),
            Decision::GiveUp { reason } => (
                Phase::Down { gave_up: true },
                EventKind::GaveUp,
                format!("{cause}; {reason}"),
            ),
        };
        if kind == EventKind::GaveUp {
            self.given_up.push(format!(
                "{} (exit {}): {detail}",
                service.spec.name,
                exit.as_code()
            ));
        }
        service.phase = phase;
        self.event(i, kind, pid, exit.as_code(), &detail);
    }

    fn start_if_due(&mut self, i: usize, now: u64) {
        let Phase::Pending { at_ns } = self.services[i].phase else {
            return;
        };
        let dependencies_up = self.services[i].spec.after.iter().all(|name| {
            self.services
                .iter()
                .any(|s| &s.spec.name == name && s.heartbeat.is_some())
        });
        if now < at_ns || !dependencies_up {
            return;
        }
        let service = &mut self.services[i];
        match spawn(&service.spec, &service.binary, &self.vehicle) {
            Ok(child) => {
                let pid = child.id();
                service.phase = Phase::Running {
                    child,
                    started_ns: now,
                    hung: false,
                };
                service.starts += 1;
                let kind = if service.starts == 1 {
                    EventKind::Started
                } else {
                    EventKind::Restarted
                };
                tracing::info!(service = %service.spec.name, pid, "started");
                self.event(i, kind, pid, 0, "");
            }
            Err(e) => {
                let why = format!("cannot start {}: {e}", service.binary.display());
                tracing::error!(service = %service.spec.name, %why);
                self.on_exit(i, Exit::Code(-1), 0, now, 0, &why);
            }
        }
    }

    /// Telemetry is best effort: a failed publish is logged, and supervision goes on, since
    /// stopping the supervisor would stop every service with it.
    fn event(&mut self, i: usize, kind: EventKind, pid: u32, exit_code: i32, detail: &str) {
        let now = self.node.now_ns();
        let event = ServiceEvent {
            service: Name::truncated(&self.services[i].spec.name),
            kind,
            pid,
            exit_code,
            detail: FixedStr::truncated(detail),
            ..Default::default()
        };
        log_failure("service event", self.events.publish(now, event));
        if let Some(ground) = &mut self.ground {
            log_failure(
                "service event over Zenoh",
                ground.events.publish(now, event),
            );
        }
    }

    fn publish_health(&mut self, now: u64) {
        let (services, _) = trackdrop_messages::BoundedVec::from_iter_truncating(
            self.services.iter().map(|s| s.health(now)),
        );
        let health = Health {
            services,
            ..Default::default()
        };
        log_failure("health table", self.health.publish(now, health));
        if let Some(ground) = &mut self.ground {
            log_failure(
                "health table over Zenoh",
                ground.health.publish(now, health),
            );
        }
    }

    /// Reaps every service that has exited; returns how many still run.
    fn reap_all(&mut self) -> usize {
        let mut running = 0;
        for service in &mut self.services {
            if let Phase::Running { child, .. } = &mut service.phase {
                match child.try_wait() {
                    Ok(Some(status)) => {
                        service.last_exit_code = exit_of(status).as_code();
                        service.phase = Phase::Down { gave_up: false };
                    }
                    _ => running += 1,
                }
            }
        }
        running
    }

    /// Waits up to `grace` for every service to exit.
    fn reap_within(&mut self, grace: Duration) -> usize {
        let deadline = std::time::Instant::now() + grace;
        loop {
            let running = self.reap_all();
            if running == 0 || std::time::Instant::now() >= deadline {
                return running;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM to every running service (all at once: each stops on its own), SIGKILL to those
    /// still there after the grace time. A process that does not even die of SIGKILL within
    /// another grace time (stuck in the kernel) is left to the kernel rather than blocking here.
    fn shutdown(&mut self) {
        let _ = self.node.set_state(ServiceState::Stopping);
        for pid in self.services.iter().filter_map(Supervised::pid) {
            signal(pid, libc::SIGTERM);
        }
        if self.reap_within(self.stop_grace) > 0 {
            for service in &self.services {
                if let Some(pid) = service.pid() {
                    tracing::warn!(service = %service.spec.name, pid, "did not stop in time, killing");
                    signal(pid, libc::SIGKILL);
                }
            }
            let stuck = self.reap_within(self.stop_grace);
            if stuck > 0 {
                tracing::error!(
                    stuck,
                    "services did not die of SIGKILL; leaving them to the kernel"
                );
            }
        }
        let now = self.node.now_ns();
        self.publish_health(now);
        tracing::info!("all services stopped");
    }
}

/// The command line of `trackdrop run` and `trackdrop-supervisor`.
#[derive(Debug, Clone, clap::Args)]
pub struct SuperviseArgs {
    /// The deploy file (TOML), e.g. deploy/sil.toml.
    pub deploy: PathBuf,
    /// Validate the deploy file and every service config it names (each service's `--check`),
    /// and exit.
    #[arg(long)]
    pub check: bool,
    /// Stop everything after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// The whole supervisor program, shared by `trackdrop run` and `trackdrop-supervisor`.
pub fn supervise_main(args: &SuperviseArgs, log_filter: &str, log_json: bool) -> ExitCode {
    init_logging(log_filter, log_json);
    let deploy_path = args.deploy.as_path();
    let check = args.check;
    let deploy = match DeployFile::load(deploy_path) {
        Ok(deploy) => deploy,
        Err(e) => {
            tracing::error!(error = %e, "cannot use the deploy file");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    // A run checks what `--check` checks, so that the two agree and a broken config stops
    // everything before anything starts.
    {
        // The router's TLS files are read when it starts; a check finds them missing first.
        let router = deploy.supervisor.zenoh.as_ref().map(|zenoh| {
            zenoh
                .to_config()
                .map(drop)
                .map_err(|e| format!("supervisor.zenoh: {e}"))
        });
        let failed: Vec<String> = deploy
            .services
            .iter()
            .filter_map(|spec| {
                check_config(spec, &deploy.vehicle)
                    .err()
                    .map(|e| format!("{}: {e}", spec.name))
            })
            .chain(router.and_then(Result::err))
            .collect();
        if !failed.is_empty() {
            for failure in &failed {
                tracing::error!("refused: {failure}");
            }
            return ExitCode::from(EXIT_CONFIG);
        }
    }
    if check {
        println!(
            "{} is valid: {} services for vehicle {}",
            deploy_path.display(),
            deploy.services.len(),
            deploy.vehicle
        );
        return ExitCode::SUCCESS;
    }
    let result = StopFlag::on_signals()
        .map_err(|e| RunError::Failed(format!("cannot install signal handlers: {e}")))
        .and_then(|stop| {
            if let Some(seconds) = args.duration_s {
                stop_after(stop.clone(), seconds)?;
            }
            let bus = IpcBus::open(&deploy.vehicle, "supervisor")?;
            let node = ServiceNode::new(bus, Arc::new(MonotonicClock), &deploy.vehicle, "supervisor", stop)?;
            tracing::info!(deploy = %deploy_path.display(), vehicle = %deploy.vehicle, services = deploy.services.len(), "supervising");
            Supervisor::new(node, &deploy)?.run()
        });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = %e, "supervisor failed");
            ExitCode::from(match e {
                RunError::Open(_) => EXIT_UNAVAILABLE,
                _ => EXIT_FAILURE,
            })
        }
    }
}

fn log_failure(what: &str, result: Result<(), trackdrop_bus::SendError>) {
    if let Err(e) = result {
        tracing::warn!(error = %e, "cannot publish the {what}");
    }
}

fn stop_after(stop: StopFlag, seconds: f64) -> Result<(), RunError> {
    let duration = Duration::try_from_secs_f64(seconds)
        .map_err(|e| RunError::Failed(format!("--duration-s {seconds}: {e}")))?;
    std::thread::Builder::new()
        .name("duration".into())
        .spawn(move || {
            std::thread::sleep(duration);
            tracing::info!(seconds, "run duration reached, stopping");
            stop.request();
        })
        .map_err(|e| RunError::Failed(format!("cannot start the duration timer: {e}")))?;
    Ok(())
}
