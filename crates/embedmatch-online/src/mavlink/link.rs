//! The open link: a reader thread that keeps [`VehicleState`] current, a
//! heartbeat thread (1 Hz), and sends. The mavlink crate frames and checks every
//! message (MAVLink 2 and 1, CRC with the dialect's extra byte); bytes that do
//! not frame, or fail the CRC, are skipped by it; the reader counts frames that
//! framed but did not decode, and messages it refused.
//! Incoming handling is capped at [`MAX_INCOMING_PER_S`] messages a second: a
//! flood is dropped, not queued.

use super::endpoint::Endpoint;
use super::outgoing::heartbeat;
use super::transport::{open, Receiver, Sender};
use super::vehicle::{Update, VehicleState};
use super::MavlinkError;
use ::mavlink::dialects::common::MavMessage;
use ::mavlink::error::MessageReadError;
use ::mavlink::{MavHeader, MavlinkReader};
use serde::Serialize;
use std::io::ErrorKind;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Heartbeat period (MAVLink's microservice convention: 1 Hz).
pub const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Incoming messages handled per second at most; the rest are dropped.
pub const MAX_INCOMING_PER_S: u64 = 2_000;
/// The component id of MAV_COMP_ID_ONBOARD_COMPUTER, this component's default.
pub const DEFAULT_COMPONENT_ID: u8 = 191;
/// The autopilot's component id (MAV_COMP_ID_AUTOPILOT1): vehicle state is read
/// from it only.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// Who we are on the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Identity {
    /// The vehicle's system id (a companion shares it).
    pub system_id: u8,
    pub component_id: u8,
}

impl Default for Identity {
    fn default() -> Self {
        Self {
            system_id: 1,
            component_id: DEFAULT_COMPONENT_ID,
        }
    }
}

/// What the reader saw, for the end-of-stream line.
#[derive(Debug, Default)]
struct Counters {
    received: AtomicU64,
    used: AtomicU64,
    refused: AtomicU64,
    unreadable: AtomicU64,
    dropped: AtomicU64,
    heartbeats_sent: AtomicU64,
}

/// The counters at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkCounts {
    /// Framed, CRC-valid messages from anyone.
    pub received: u64,
    /// Vehicle state stored from them.
    pub used: u64,
    /// Vehicle messages refused for values out of range.
    pub refused: u64,
    /// Frames with a good CRC that did not decode (an id outside the common
    /// dialect is skipped earlier, by its unknown CRC extra), and read errors.
    pub unreadable: u64,
    /// Dropped by the rate cap.
    pub dropped: u64,
    pub heartbeats_sent: u64,
}

/// An open MAVLink link.
pub struct Link {
    sender: Arc<Sender>,
    identity: Identity,
    sequence: Arc<AtomicU8>,
    state: Arc<Mutex<VehicleState>>,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Link {
    /// Opens `text` (see [`Endpoint`]) and starts the reader and the heartbeat.
    pub fn open(text: &str, identity: Identity) -> Result<Link, MavlinkError> {
        let endpoint = Endpoint::parse(text)?;
        let (sender, receiver) = open(&endpoint, text)?;
        let mut link = Link {
            sender: Arc::new(sender),
            identity,
            sequence: Arc::new(AtomicU8::new(0)),
            state: Arc::new(Mutex::new(VehicleState::default())),
            counters: Arc::new(Counters::default()),
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::new(),
        };
        link.start_reader(receiver);
        link.start_heartbeat();
        Ok(link)
    }

    /// The vehicle state now.
    pub fn vehicle(&self) -> VehicleState {
        self.state
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Sends `msg` as MAVLink 2. `Ok(false)`: nobody to send to yet.
    pub fn send(&self, msg: &MavMessage) -> std::io::Result<bool> {
        send_with(&self.sender, self.identity, &self.sequence, msg)
    }

    pub fn counts(&self) -> LinkCounts {
        let c = &self.counters;
        LinkCounts {
            received: c.received.load(Ordering::Relaxed),
            used: c.used.load(Ordering::Relaxed),
            refused: c.refused.load(Ordering::Relaxed),
            unreadable: c.unreadable.load(Ordering::Relaxed),
            dropped: c.dropped.load(Ordering::Relaxed),
            heartbeats_sent: c.heartbeats_sent.load(Ordering::Relaxed),
        }
    }

    /// Where sends go now, in words.
    pub fn peer(&self) -> Option<String> {
        self.sender.peer_text()
    }

    fn start_reader(&mut self, receiver: Receiver) {
        let state = Arc::clone(&self.state);
        let counters = Arc::clone(&self.counters);
        let stop = Arc::clone(&self.stop);
        let own = self.identity;
        self.threads.push(std::thread::spawn(move || {
            read_loop(receiver, &state, &counters, &stop, own);
        }));
    }

    fn start_heartbeat(&mut self) {
        let sender = Arc::clone(&self.sender);
        let sequence = Arc::clone(&self.sequence);
        let counters = Arc::clone(&self.counters);
        let stop = Arc::clone(&self.stop);
        let identity = self.identity;
        self.threads.push(std::thread::spawn(move || {
            let beat = heartbeat();
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                if Instant::now() >= next {
                    // A failed heartbeat is retried at the next period.
                    if let Ok(true) = send_with(&sender, identity, &sequence, &beat) {
                        counters.heartbeats_sent.fetch_add(1, Ordering::Relaxed);
                    }
                    next += HEARTBEAT_PERIOD;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }));
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn send_with(
    sender: &Sender,
    identity: Identity,
    sequence: &AtomicU8,
    msg: &MavMessage,
) -> std::io::Result<bool> {
    let header = MavHeader {
        system_id: u32::from(identity.system_id),
        component_id: identity.component_id,
        sequence: sequence.fetch_add(1, Ordering::Relaxed),
    };
    let mut frame = Vec::with_capacity(::mavlink::consts::MAX_FRAME_SIZE);
    ::mavlink::write_v2_msg(&mut frame, header, msg)
        .map_err(|e| std::io::Error::new(ErrorKind::InvalidData, e.to_string()))?;
    sender.send(&frame)
}

fn read_loop(
    receiver: Receiver,
    state: &Mutex<VehicleState>,
    counters: &Counters,
    stop: &AtomicBool,
    own: Identity,
) {
    let mut reader = MavlinkReader::new(receiver);
    let mut window_start = Instant::now();
    let mut in_window = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let (header, msg) = match reader.read_any_message::<MavMessage>() {
            Ok(m) => m,
            Err(MessageReadError::Io(e))
                if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) =>
            {
                continue;
            }
            Err(MessageReadError::Io(e)) if e.kind() == ErrorKind::UnexpectedEof => {
                // The end of a datagram inside a frame: what was there is lost.
                counters.unreadable.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            Err(MessageReadError::Io(_)) => {
                // A socket or device error: counted, and not spun on.
                counters.unreadable.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
            Err(MessageReadError::Parse(_)) => {
                counters.unreadable.fetch_add(1, Ordering::Relaxed);
                continue;
            }
        };
        let now = Instant::now();
        if now.duration_since(window_start) >= Duration::from_secs(1) {
            window_start = now;
            in_window = 0;
        }
        in_window += 1;
        if in_window > MAX_INCOMING_PER_S {
            counters.dropped.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        counters.received.fetch_add(1, Ordering::Relaxed);
        let from_vehicle = header.component_id == AUTOPILOT_COMPONENT_ID
            && header.system_id == u32::from(own.system_id);
        if !from_vehicle {
            continue;
        }
        let update = state
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .update(&msg, now);
        match update {
            Update::Stored => counters.used.fetch_add(1, Ordering::Relaxed),
            Update::Refused => counters.refused.fetch_add(1, Ordering::Relaxed),
            Update::Ignored => 0,
        };
    }
}
