//! A connection to an autopilot, by a connection string as MAVLink tools take them
//! (`tcpout:127.0.0.1:5760`, `udpin:0.0.0.0:14550`, `serial:/dev/ttyACM0:921600`). A reader
//! thread stamps every message on arrival and hands it over; when the connection fails it
//! reconnects until the service stops, so a missing autopilot is a wait, not a crash. The
//! bridge holds one to its autopilot; the simulated world holds one to the external autopilot
//! whose vehicle it follows.

use std::io::ErrorKind;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{Connection, MavConnection, MavHeader};
use trackdrop_runtime::Clock;

pub struct Incoming {
    pub header: MavHeader,
    pub message: MavMessage,
    pub arrival_ns: u64,
}

type Shared = Arc<RwLock<Option<Arc<Connection<MavMessage>>>>>;

pub struct Link {
    connection: Shared,
    pub inbox: Receiver<Incoming>,
    stop: Arc<AtomicBool>,
    /// Bytes the reader could not make a message of.
    pub garbage: Arc<AtomicU64>,
}

impl Link {
    pub fn start(address: String, retry: Duration, clock: Arc<dyn Clock>) -> std::io::Result<Self> {
        let connection: Shared = Arc::new(RwLock::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let garbage = Arc::new(AtomicU64::new(0));
        let (sender, inbox) = channel();
        let (shared, stopping, bad) = (connection.clone(), stop.clone(), garbage.clone());
        std::thread::Builder::new().name("mavlink-link".into()).spawn(move || {
            let mut logged = false;
            while !stopping.load(Ordering::Relaxed) {
                let open = match mavlink::connect::<MavMessage>(&address) {
                    Ok(open) => Arc::new(open),
                    Err(e) => {
                        if !logged {
                            tracing::warn!(%address, error = %e, "no autopilot yet; retrying");
                            logged = true;
                        }
                        std::thread::sleep(retry);
                        continue;
                    }
                };
                tracing::info!(%address, "autopilot link open");
                logged = false;
                *shared.write().unwrap_or_else(|e| e.into_inner()) = Some(open.clone());
                loop {
                    if stopping.load(Ordering::Relaxed) {
                        return;
                    }
                    match open.recv() {
                        Ok((header, message)) => {
                            let incoming = Incoming {
                                header,
                                message,
                                arrival_ns: clock.now_ns(),
                            };
                            if sender.send(incoming).is_err() {
                                return;
                            }
                        }
                        Err(MessageReadError::Parse(_)) => {
                            bad.fetch_add(1, Ordering::Relaxed);
                        }
                        // The TCP transport reads with a timeout: quiet is not lost (the
                        // heartbeat timeout decides that).
                        Err(MessageReadError::Io(e))
                            if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                        Err(MessageReadError::Io(e)) => {
                            tracing::warn!(%address, error = %e, "autopilot link lost; reconnecting");
                            break;
                        }
                    }
                }
                *shared.write().unwrap_or_else(|e| e.into_inner()) = None;
                std::thread::sleep(retry);
            }
        })?;
        Ok(Self {
            connection,
            inbox,
            stop,
            garbage,
        })
    }

    /// Sends if connected; false if there is no link to send on.
    pub fn send(&self, header: &MavHeader, message: &MavMessage) -> bool {
        let connection = self
            .connection
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        connection.is_some_and(|c| c.send(header, message).is_ok())
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        // The reader may sit in a blocking receive; it ends with the process.
        self.stop.store(true, Ordering::Relaxed);
    }
}
