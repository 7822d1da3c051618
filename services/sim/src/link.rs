//! The simulator's MAVLink endpoints, where ArduPilot SITL has them: a TCP server (any number
//! of clients, each read on its own thread), or TCP serial ports as SITL's (each serves one
//! client at a time; a second waits unanswered until the first leaves,
//! `AP_HAL_SITL/UARTDriver.cpp`), and a UDP client that sends to a GCS port and takes commands
//! from whoever answers there. Garbage on the wire is skipped and counted; a client that goes
//! away is dropped without disturbing the others.

use std::io::{ErrorKind, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader};

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot listen for MAVLink on tcp {address}: {source}")]
    Listen {
        address: String,
        source: std::io::Error,
    },
    #[error("cannot open the MAVLink UDP output to {address}: {source}")]
    Udp {
        address: String,
        source: std::io::Error,
    },
}

/// Which link a message came in on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// A TCP client, by the number it was given when it connected.
    Client(u64),
    Udp,
}

pub struct Incoming {
    pub header: MavHeader,
    pub message: MavMessage,
    pub origin: Origin,
}

struct Port {
    listener: TcpListener,
    clients: Vec<(u64, TcpStream)>,
    /// SITL's serial port: one client at a time.
    one_client: bool,
}

pub struct Links {
    ports: Vec<Port>,
    udp: Option<(UdpSocket, SocketAddr)>,
    inbox: Receiver<Incoming>,
    inbox_sender: Sender<Incoming>,
    connected: u64,
    /// Bytes that were not a valid MAVLink message (bad CRC, unknown id, noise).
    pub garbage: Arc<AtomicU64>,
}

impl Links {
    /// One TCP server for any number of clients; `udp_send` empty: no UDP output.
    pub fn open(tcp_listen: &str, udp_send: &str) -> Result<Self, LinkError> {
        Self::with_ports(&[tcp_listen], false, udp_send)
    }

    /// TCP ports as SITL's serial ports, one client each.
    pub fn open_serial(ports: &[String], udp_send: &str) -> Result<Self, LinkError> {
        let ports: Vec<&str> = ports.iter().map(String::as_str).collect();
        Self::with_ports(&ports, true, udp_send)
    }

    fn with_ports(addresses: &[&str], one_client: bool, udp_send: &str) -> Result<Self, LinkError> {
        let mut ports = Vec::new();
        for address in addresses {
            let listen_error = |source| LinkError::Listen {
                address: address.to_string(),
                source,
            };
            let listener = TcpListener::bind(address).map_err(listen_error)?;
            listener.set_nonblocking(true).map_err(listen_error)?;
            ports.push(Port {
                listener,
                clients: Vec::new(),
                one_client,
            });
        }
        let udp = if udp_send.is_empty() {
            None
        } else {
            let udp_error = |source| LinkError::Udp {
                address: udp_send.into(),
                source,
            };
            let target = udp_send
                .to_socket_addrs()
                .map_err(udp_error)?
                .next()
                .ok_or_else(|| udp_error(ErrorKind::NotFound.into()))?;
            let bind = if target.is_ipv4() {
                "0.0.0.0:0"
            } else {
                "[::]:0"
            };
            let socket = UdpSocket::bind(bind).map_err(udp_error)?;
            socket.set_nonblocking(true).map_err(udp_error)?;
            Some((socket, target))
        };
        let (inbox_sender, inbox) = channel();
        Ok(Self {
            ports,
            udp,
            inbox,
            inbox_sender,
            connected: 0,
            garbage: Arc::new(AtomicU64::new(0)),
        })
    }

    /// The first port's address.
    pub fn tcp_address(&self) -> std::io::Result<SocketAddr> {
        self.ports[0].listener.local_addr()
    }

    pub fn clients(&self) -> usize {
        self.ports.iter().map(|p| p.clients.len()).sum()
    }

    /// Accepts new TCP clients and gathers everything received since the last call.
    pub fn receive(&mut self) -> Vec<Incoming> {
        for i in 0..self.ports.len() {
            // A serial port with its client leaves the next one waiting, as SITL does.
            while !self.ports[i].one_client || self.ports[i].clients.is_empty() {
                let Ok((stream, peer)) = self.ports[i].listener.accept() else {
                    break;
                };
                self.connected += 1;
                let id = self.connected;
                match self.spawn_reader(&stream, Origin::Client(id)) {
                    Ok(()) => {
                        tracing::info!(%peer, "MAVLink client connected");
                        self.ports[i].clients.push((id, stream));
                    }
                    Err(e) => tracing::warn!(%peer, error = %e, "cannot serve MAVLink client"),
                }
            }
        }
        if let Some((socket, _)) = &self.udp {
            let mut datagram = [0u8; 65536];
            while let Ok(n) = socket.recv(&mut datagram) {
                read_all(
                    &datagram[..n],
                    &self.inbox_sender,
                    &self.garbage,
                    Origin::Udp,
                );
            }
        }
        self.inbox.try_iter().collect()
    }

    fn spawn_reader(&self, stream: &TcpStream, origin: Origin) -> std::io::Result<()> {
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        // A GCS that stops reading must not stall the simulation.
        stream.set_write_timeout(Some(Duration::from_millis(200)))?;
        let reader = stream.try_clone()?;
        let sender = self.inbox_sender.clone();
        let garbage = self.garbage.clone();
        std::thread::Builder::new()
            .name("mavlink-tcp".into())
            .spawn(move || read_all(reader, &sender, &garbage, origin))?;
        Ok(())
    }

    /// Sends one serialized message to every client and to the UDP output.
    pub fn send(&mut self, bytes: &[u8]) {
        self.send_except(bytes, None);
    }

    /// Passes a message that came in on `origin` on to every other link, as ArduPilot routes
    /// between its channels (`GCS_MAVLink/MAVLink_routing.cpp`): what a companion computer
    /// sends for the ground station reaches it.
    pub fn forward(&mut self, bytes: &[u8], origin: Origin) {
        self.send_except(bytes, Some(origin));
    }

    fn send_except(&mut self, bytes: &[u8], except: Option<Origin>) {
        for port in &mut self.ports {
            port.clients.retain_mut(|(id, client)| {
                if except == Some(Origin::Client(*id)) {
                    return true;
                }
                match client.write_all(bytes) {
                    Ok(()) => true,
                    Err(e) => {
                        tracing::info!(error = %e, "MAVLink client gone");
                        // Unblocks its reader thread too.
                        let _ = client.shutdown(std::net::Shutdown::Both);
                        false
                    }
                }
            });
        }
        if let Some((socket, target)) = self.udp.as_ref().filter(|_| except != Some(Origin::Udp)) {
            // Nobody listening on the GCS port is normal (ECONNREFUSED comes back on loopback).
            let _ = socket.send_to(bytes, target);
        }
    }
}

impl Drop for Links {
    fn drop(&mut self) {
        for (_, client) in self.ports.iter().flat_map(|p| &p.clients) {
            let _ = client.shutdown(std::net::Shutdown::Both);
        }
    }
}

/// Reads messages until the source ends, skipping what does not parse.
fn read_all(
    source: impl std::io::Read,
    sender: &Sender<Incoming>,
    garbage: &AtomicU64,
    origin: Origin,
) {
    let mut reader = MavlinkReader::new(source);
    loop {
        match reader.read_any_message::<MavMessage>() {
            Ok((header, message)) => {
                let incoming = Incoming {
                    header,
                    message,
                    origin,
                };
                if sender.send(incoming).is_err() {
                    return;
                }
            }
            Err(MessageReadError::Parse(_)) => {
                garbage.fetch_add(1, Ordering::Relaxed);
            }
            Err(MessageReadError::Io(_)) => return,
        }
    }
}
