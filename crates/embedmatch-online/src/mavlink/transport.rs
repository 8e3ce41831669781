//! Bytes to and from the vehicle: one UDP socket or one serial port. The
//! sending half is shared by the heartbeat and the fixes; the receiving half
//! belongs to the reader thread and hands it bytes through `Read`, a datagram
//! (at most 64 KiB) or a serial read at a time, returning after a short wait
//! when nothing arrives so that the thread can notice it should stop.

use super::endpoint::Endpoint;
use super::serial::open_serial;
use super::MavlinkError;
use std::fs::File;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

/// How long a receive waits before the reader looks at its stop flag.
pub const RECEIVE_WAIT: Duration = Duration::from_millis(200);
/// The largest UDP datagram.
const MAX_DATAGRAM: usize = 65_536;

/// Where sends go.
pub enum Sender {
    Udp {
        socket: UdpSocket,
        /// udpout: the vehicle's address; udpin: the last address heard from,
        /// none before the vehicle has spoken.
        peer: Arc<Mutex<Option<SocketAddr>>>,
    },
    Serial(Mutex<File>),
}

/// Where bytes come from.
pub enum Receiver {
    Udp {
        socket: UdpSocket,
        peer: Arc<Mutex<Option<SocketAddr>>>,
        /// udpout: only datagrams from the vehicle's address are read, so that
        /// nothing else on the network can pose as the vehicle.
        only_from: Option<SocketAddr>,
        datagram: Vec<u8>,
        start: usize,
        end: usize,
    },
    Serial(File),
}

/// Opens `endpoint` (`text` is how the user wrote it, for errors).
pub fn open(endpoint: &Endpoint, text: &str) -> Result<(Sender, Receiver), MavlinkError> {
    let fail = |what: String| MavlinkError::Open {
        endpoint: super::endpoint::shorten(text),
        what,
    };
    match endpoint {
        Endpoint::UdpOut { host, port } => {
            let target = resolve(host, *port).map_err(fail)?;
            let local = if target.is_ipv4() {
                SocketAddr::from((std::net::Ipv4Addr::UNSPECIFIED, 0))
            } else {
                SocketAddr::from((std::net::Ipv6Addr::UNSPECIFIED, 0))
            };
            let socket = UdpSocket::bind(local)
                .map_err(|e| fail(format!("cannot open a UDP socket: {e}")))?;
            udp_pair(socket, Some(target)).map_err(|e| fail(e.to_string()))
        }
        Endpoint::UdpIn { host, port } => {
            let addr = resolve(host, *port).map_err(fail)?;
            let socket =
                UdpSocket::bind(addr).map_err(|e| fail(format!("cannot listen on {addr}: {e}")))?;
            udp_pair(socket, None).map_err(|e| fail(e.to_string()))
        }
        Endpoint::Serial { device, baud } => {
            let file = open_serial(device, *baud)
                .map_err(|e| fail(format!("cannot open {device}: {e}")))?;
            let reader = file
                .try_clone()
                .map_err(|e| fail(format!("cannot share {device}: {e}")))?;
            Ok((Sender::Serial(Mutex::new(file)), Receiver::Serial(reader)))
        }
    }
}

fn resolve(host: &str, port: u16) -> Result<SocketAddr, String> {
    let mut addrs = (host, port)
        .to_socket_addrs()
        .map_err(|e| format!("cannot resolve host {host:?}: {e}"))?;
    addrs
        .next()
        .ok_or_else(|| format!("host {host:?} has no address"))
}

fn udp_pair(socket: UdpSocket, target: Option<SocketAddr>) -> io::Result<(Sender, Receiver)> {
    socket.set_read_timeout(Some(RECEIVE_WAIT))?;
    let peer = Arc::new(Mutex::new(target));
    let reader = socket.try_clone()?;
    Ok((
        Sender::Udp {
            socket,
            peer: Arc::clone(&peer),
        },
        Receiver::Udp {
            socket: reader,
            peer,
            only_from: target,
            datagram: vec![0; MAX_DATAGRAM],
            start: 0,
            end: 0,
        },
    ))
}

impl Sender {
    /// Sends one framed message. `Ok(false)`: nobody to send to yet (udpin
    /// before the vehicle spoke).
    pub fn send(&self, frame: &[u8]) -> io::Result<bool> {
        match self {
            Sender::Udp { socket, peer } => {
                let to = *peer.lock().unwrap_or_else(PoisonError::into_inner);
                match to {
                    Some(to) => socket.send_to(frame, to).map(|_| true),
                    None => Ok(false),
                }
            }
            Sender::Serial(file) => {
                let mut f = file.lock().unwrap_or_else(PoisonError::into_inner);
                f.write_all(frame)?;
                Ok(true)
            }
        }
    }

    /// The address sends go to, in words (for the log).
    pub fn peer_text(&self) -> Option<String> {
        match self {
            Sender::Udp { peer, .. } => peer
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .map(|a| a.to_string()),
            Sender::Serial(_) => Some("serial".into()),
        }
    }
}

impl Read for Receiver {
    /// Bytes of the current datagram, or of the next one; `TimedOut` (or
    /// `WouldBlock`) when nothing arrived within [`RECEIVE_WAIT`], which the
    /// reader treats as "nothing yet".
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Receiver::Serial(f) => match f.read(buf)? {
                0 => Err(io::ErrorKind::TimedOut.into()),
                n => Ok(n),
            },
            Receiver::Udp {
                socket,
                peer,
                only_from,
                datagram,
                start,
                end,
            } => {
                while *start == *end {
                    let (n, from) = socket.recv_from(datagram)?;
                    if only_from.is_some_and(|v| v != from) {
                        // Not the vehicle: dropped, and the reader gets a turn.
                        return Err(io::ErrorKind::WouldBlock.into());
                    }
                    if only_from.is_none() {
                        *peer.lock().unwrap_or_else(PoisonError::into_inner) = Some(from);
                    }
                    *start = 0;
                    *end = n;
                }
                let n = buf.len().min(*end - *start);
                buf[..n].copy_from_slice(&datagram[*start..*start + n]);
                *start += n;
                Ok(n)
            }
        }
    }
}
