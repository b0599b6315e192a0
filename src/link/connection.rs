//! The connection to one vehicle: our own tokio UDP socket, TCP connection or serial port
//! ([`super::transport`]), the `mavlink` crate's frame serialisation, and everything that
//! crosses the wire logged byte-exact into the run's tlog as it happens.
//!
//! - [`Link::open`] binds the socket (or connects, listens, opens the port) and spawns the
//!   receiver task, which decodes every datagram, or cuts the byte stream into frames
//!   ([`super::codec`]), counts sequence gaps, CRC errors and rejected signatures, writes each
//!   good frame to the tlog, keeps only traffic from the chosen vehicle, and forwards it as
//!   [`Received`] on an unbounded channel (nothing is dropped between socket and flight).
//! - The target vehicle is `--target` or the first autopilot whose HEARTBEAT is heard; traffic
//!   from other systems is counted and ignored, and mavid never addresses another system.
//! - [`Link::send`] stamps our ids (255/190 by default) and sequence number, signs when a key is
//!   configured, logs the frame, and sends it. [`Link::command_long`] retries until a matching
//!   COMMAND_ACK arrives.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState, MavType, COMMAND_LONG_DATA,
    HEARTBEAT_DATA,
};
use mavlink::{MavHeader, SigningConfig, SigningData};
use serde::Serialize;
use tokio::net::UdpSocket;
use tokio::sync::{broadcast, mpsc};

use super::codec::{decode_datagram, encode, Decoded, StreamDecoder};
use super::telemetry::{decode, Telemetry};
pub use super::transport::Address;
use super::transport::{AddressError, OpenError, Opener};
use crate::data::tlog::TlogWriter;

/// Errors of the MAVLink link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The `--connect` string is not one mavid understands.
    #[error(transparent)]
    BadAddress(#[from] AddressError),
    /// The TCP connection or serial port could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// Binding or sending on the socket failed.
    #[error("UDP socket error on {what}: {source}")]
    Socket {
        /// What we were doing.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Nothing to send to yet (udpin before any datagram arrived, tcpin before a client
    /// connected, a TCP or serial stream that is down).
    #[error(
        "no vehicle to send to yet: nothing has been received on the udpin socket, no client is connected to tcpin, or the stream is down; check the vehicle sends to this port"
    )]
    NoPeer,
    /// The signing key file is unusable.
    #[error("signing key {path}: {message}")]
    SigningKey {
        /// The file.
        path: String,
        /// What is wrong with it.
        message: String,
    },
    /// A command got no COMMAND_ACK after all retries.
    #[error("{command} got no COMMAND_ACK after {tries} tries of {timeout_s} s each")]
    NoAck {
        /// Command name.
        command: String,
        /// Tries made.
        tries: u32,
        /// Wait per try, s.
        timeout_s: f64,
    },
    /// The vehicle answered a command with a refusal.
    #[error("{command} was refused by the vehicle: MAV_RESULT {result} ({meaning})")]
    Refused {
        /// Command name.
        command: String,
        /// MAV_RESULT number.
        result: u32,
        /// Its name.
        meaning: &'static str,
    },
    /// Writing the tlog failed (the disk is full or gone).
    #[error("cannot write run.tlog: {0}")]
    Tlog(std::io::Error),
    /// The receiver task stopped (socket closed).
    #[error("the link's receiver stopped")]
    Closed,
}

/// A MAVLink 2 signing key (32 bytes) and our link id.
#[derive(Clone)]
pub struct SigningKey {
    /// The secret key.
    pub key: [u8; 32],
    /// Link id put in our signatures.
    pub link_id: u8,
}

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SigningKey(<secret>, link {})", self.link_id)
    }
}

impl SigningKey {
    /// Read a key file: 32 raw bytes, or 64 hex digits (whitespace ignored).
    pub fn from_file(path: &Path) -> Result<SigningKey, LinkError> {
        let err = |m: &str| LinkError::SigningKey {
            path: path.display().to_string(),
            message: m.to_string(),
        };
        let bytes = std::fs::read(path).map_err(|e| err(&e.to_string()))?;
        let key = if bytes.len() == 32 {
            let mut k = [0u8; 32];
            k.copy_from_slice(&bytes);
            k
        } else {
            let text: String = String::from_utf8_lossy(&bytes)
                .chars()
                .filter(|c| !c.is_whitespace())
                .collect();
            if text.len() != 64 {
                return Err(err(
                    "expected 32 raw bytes or 64 hex digits (e.g. `openssl rand -hex 32 > key`)",
                ));
            }
            let mut k = [0u8; 32];
            for (i, slot) in k.iter_mut().enumerate() {
                *slot = u8::from_str_radix(&text[2 * i..2 * i + 2], 16)
                    .map_err(|_| err("not hexadecimal"))?;
            }
            k
        };
        Ok(SigningKey { key, link_id: 0 })
    }
}

/// Settings of a [`Link`].
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Where the vehicle is.
    pub address: Address,
    /// Our system id (255, the GCS convention ArduPilot expects).
    pub system_id: u8,
    /// Our component id (190, MAV_COMP_ID_MISSIONPLANNER).
    pub component_id: u8,
    /// Sign what we send and accept only correctly signed frames.
    pub signing: Option<SigningKey>,
    /// Only talk to this system id; `None`: the first autopilot heard.
    pub target_system: Option<u8>,
}

impl LinkConfig {
    /// Defaults: 255/190, no signing, first autopilot heard.
    pub fn new(address: Address) -> LinkConfig {
        LinkConfig {
            address,
            system_id: 255,
            component_id: 190,
            signing: None,
            target_system: None,
        }
    }
}

/// Link statistics, as written into `run.json` under `link`.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct LinkStats {
    /// UDP datagrams received.
    pub datagrams_received: u64,
    /// Frames from the target vehicle accepted.
    pub frames_received: u64,
    /// Frames sent by us (handed to the socket; `send_errors` of them failed there).
    pub frames_sent: u64,
    /// Frames missing by sequence-number gaps of the target's components.
    pub packets_lost: u64,
    /// Frames whose checksum did not match.
    pub crc_errors: u64,
    /// Frames with a message id unknown to the ardupilotmega dialect.
    pub unknown_messages: u64,
    /// Frames that passed the checksum but did not parse.
    pub bad_payloads: u64,
    /// Datagrams with bytes that were not whole frames.
    pub truncated: u64,
    /// Unsigned frames dropped because signing is on.
    pub unsigned_rejected: u64,
    /// Frames with a wrong signature (or replayed timestamp) dropped.
    pub bad_signatures: u64,
    /// Frames from systems other than the target, ignored.
    pub other_systems_ignored: u64,
    /// Frames heard before any autopilot HEARTBEAT chose the target, ignored.
    pub before_target_ignored: u64,
    /// Sends that failed at the socket.
    pub send_errors: u64,
    /// Bytes received (every datagram or read, whatever it held).
    pub bytes_received: u64,
    /// Bytes of the frames sent.
    pub bytes_sent: u64,
    /// Bytes of a TCP or serial stream skipped while resynchronising on a start byte.
    pub garbage_bytes: u64,
    /// RADIO_STATUS frames accepted from a telemetry radio (any system id).
    pub radio_status_received: u64,
}

impl LinkStats {
    /// The counts accumulated since `before` (a snapshot taken earlier on the same link).
    pub fn since(&self, before: &LinkStats) -> LinkStats {
        LinkStats {
            datagrams_received: self.datagrams_received - before.datagrams_received,
            frames_received: self.frames_received - before.frames_received,
            frames_sent: self.frames_sent - before.frames_sent,
            packets_lost: self.packets_lost - before.packets_lost,
            crc_errors: self.crc_errors - before.crc_errors,
            unknown_messages: self.unknown_messages - before.unknown_messages,
            bad_payloads: self.bad_payloads - before.bad_payloads,
            truncated: self.truncated - before.truncated,
            unsigned_rejected: self.unsigned_rejected - before.unsigned_rejected,
            bad_signatures: self.bad_signatures - before.bad_signatures,
            other_systems_ignored: self.other_systems_ignored - before.other_systems_ignored,
            before_target_ignored: self.before_target_ignored - before.before_target_ignored,
            send_errors: self.send_errors - before.send_errors,
            bytes_received: self.bytes_received - before.bytes_received,
            bytes_sent: self.bytes_sent - before.bytes_sent,
            garbage_bytes: self.garbage_bytes - before.garbage_bytes,
            radio_status_received: self.radio_status_received - before.radio_status_received,
        }
    }
}

/// A message from the target vehicle, as the receiver task forwards it.
#[derive(Debug, Clone)]
pub struct Received {
    /// Ground-station monotonic time of arrival.
    pub at: Instant,
    /// Sender ids and sequence.
    pub header: MavHeader,
    /// The message.
    pub msg: MavMessage,
    /// Its decoded telemetry, when it is one mavid uses.
    pub telemetry: Option<Telemetry>,
    /// [`LinkStats::frames_received`] counting this frame: frames logged to a tlog that was
    /// detached when `frames_received` was N are exactly those with `index <= N`.
    pub index: u64,
}

/// The wire under a link: datagrams, or a byte stream written by its own task.
enum Wire {
    Udp {
        socket: UdpSocket,
        peer: Mutex<Option<SocketAddr>>,
    },
    Stream {
        out: mpsc::UnboundedSender<Vec<u8>>,
        connected: AtomicBool,
        local: Option<SocketAddr>,
    },
}

struct Shared {
    wire: Wire,
    config: LinkConfig,
    sign: Option<SigningData>,
    verify: Option<SigningData>,
    send_state: Mutex<u8>,
    tlog: Mutex<Option<TlogWriter>>,
    tlog_error: Mutex<Option<std::io::Error>>,
    stats: Mutex<LinkStats>,
    target: Mutex<Option<(u8, u8)>>,
    last_seq: Mutex<std::collections::HashMap<(u8, u8), u8>>,
    acks: broadcast::Sender<(u32, u32)>,
    closed: AtomicBool,
    opened: Instant,
}

/// A MAVLink connection to one vehicle. Cheap to clone (an `Arc` inside); all methods take
/// `&self`, so the heartbeat, streamer and flight tasks share it.
#[derive(Clone)]
pub struct Link {
    shared: Arc<Shared>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A poisoned lock only means another task panicked while holding it; the data is plain
    // counters and buffers, still usable.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Microseconds since 1970-01-01 UTC (the tlog timestamp).
pub fn unix_time_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Name of a MAV_RESULT.
pub fn mav_result_name(result: u32) -> &'static str {
    match result {
        0 => "ACCEPTED",
        1 => "TEMPORARILY_REJECTED",
        2 => "DENIED",
        3 => "UNSUPPORTED",
        4 => "FAILED",
        5 => "IN_PROGRESS",
        6 => "CANCELLED",
        _ => "UNKNOWN",
    }
}

impl Link {
    /// Bind the socket (connect over TCP, listen on TCP, open the serial port) and start the
    /// receiver task. Returns the link and the channel of messages from the target vehicle. A
    /// refused TCP connection or a serial port that cannot be opened is an error now.
    pub async fn open(
        config: LinkConfig,
    ) -> Result<(Link, mpsc::UnboundedReceiver<Received>), LinkError> {
        let (wire, stream) = open_wire(&config.address).await?;
        let sign = config
            .signing
            .as_ref()
            .map(|k| SigningData::from_config(SigningConfig::new(k.key, k.link_id, true, false)));
        let verify = config
            .signing
            .as_ref()
            .map(|k| SigningData::from_config(SigningConfig::new(k.key, k.link_id, false, false)));
        let target = config.target_system.map(|s| (s, 0));
        let (acks, _) = broadcast::channel(64);
        let shared = Arc::new(Shared {
            wire,
            config,
            sign,
            verify,
            send_state: Mutex::new(0),
            tlog: Mutex::new(None),
            tlog_error: Mutex::new(None),
            stats: Mutex::new(LinkStats::default()),
            target: Mutex::new(target),
            last_seq: Mutex::new(Default::default()),
            acks,
            closed: AtomicBool::new(false),
            opened: Instant::now(),
        });
        let (tx, rx) = mpsc::unbounded_channel();
        let link = Link { shared };
        let rl = link.clone();
        match stream {
            None => tokio::spawn(async move { rl.receive_loop(tx).await }),
            Some(s) => tokio::spawn(async move { rl.stream_loop(s, tx).await }),
        };
        Ok((link, rx))
    }

    /// Local address of the socket (useful with port 0): the UDP socket, the TCP listener of
    /// `tcpin:`, or our end of a `tcp:` connection. An error for a serial port.
    pub fn local_addr(&self) -> Result<SocketAddr, LinkError> {
        let none = || LinkError::Socket {
            what: "local_addr".into(),
            source: std::io::Error::other("a serial link has no socket address"),
        };
        match &self.shared.wire {
            Wire::Udp { socket, .. } => socket.local_addr().map_err(|e| LinkError::Socket {
                what: "local_addr".into(),
                source: e,
            }),
            Wire::Stream { local, .. } => local.ok_or_else(none),
        }
    }

    /// Start logging every frame sent and received into `tlog` (from now on). Returns the
    /// statistics at that instant, so the frames logged are exactly those counted after it.
    pub fn attach_tlog(&self, tlog: TlogWriter) -> LinkStats {
        let mut guard = lock(&self.shared.tlog);
        *guard = Some(tlog);
        lock(&self.shared.stats).clone()
    }

    /// Stop logging and give the tlog writer back (synced to disk), with the statistics at
    /// that instant.
    pub fn detach_tlog(&self) -> (Option<TlogWriter>, LinkStats) {
        let mut guard = lock(&self.shared.tlog);
        let mut w = guard.take();
        let stats = lock(&self.shared.stats).clone();
        drop(guard);
        if let Some(w) = w.as_mut() {
            let _ = w.sync();
        }
        (w, stats)
    }

    /// The first tlog write error, if any happened (logging stops at the first one).
    pub fn tlog_error(&self) -> Option<String> {
        lock(&self.shared.tlog_error)
            .as_ref()
            .map(|e| e.to_string())
    }

    /// A copy of the statistics so far.
    pub fn stats(&self) -> LinkStats {
        lock(&self.shared.stats).clone()
    }

    /// Whether what mavid sends is signed.
    pub fn is_signed(&self) -> bool {
        self.shared.sign.is_some()
    }

    /// The chosen vehicle (system, component), once known.
    pub fn target(&self) -> Option<(u8, u8)> {
        *lock(&self.shared.target)
    }

    /// Seconds since the link was opened (ground-station monotonic clock).
    pub fn gcs_time(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.shared.opened)
            .as_secs_f64()
    }

    /// Stop the receiver task.
    pub fn close(&self) {
        self.shared.closed.store(true, Ordering::SeqCst);
    }

    /// Log one frame and update the statistics under the same lock, so a tlog attached or
    /// detached between two frames holds exactly the frames counted in between.
    fn log_frame(&self, bytes: &[u8], count: impl FnOnce(&mut LinkStats)) {
        let mut guard = lock(&self.shared.tlog);
        count(&mut lock(&self.shared.stats));
        if let Some(w) = guard.as_mut() {
            if let Err(e) = w.write_record(unix_time_us(), bytes) {
                tracing::error!("tlog write failed, logging stops: {e}");
                *guard = None;
                *lock(&self.shared.tlog_error) = Some(e);
            }
        }
    }

    /// Send one message to the vehicle (non-blocking; usable from any thread). Fails with
    /// [`LinkError::NoPeer`] on a udpin link before anything was heard.
    pub fn send(&self, msg: &MavMessage) -> Result<(), LinkError> {
        let peer = match &self.shared.wire {
            Wire::Udp { peer, .. } => Some((*lock(peer)).ok_or(LinkError::NoPeer)?),
            Wire::Stream { connected, .. } => {
                if !connected.load(Ordering::SeqCst) {
                    return Err(LinkError::NoPeer);
                }
                None
            }
        };
        let bytes = {
            let mut seq = lock(&self.shared.send_state);
            let header = MavHeader {
                system_id: u32::from(self.shared.config.system_id),
                component_id: self.shared.config.component_id,
                sequence: *seq,
            };
            *seq = seq.wrapping_add(1);
            let bytes = encode(header, msg, self.shared.sign.as_ref());
            self.log_frame(&bytes, |st| {
                st.frames_sent += 1;
                st.bytes_sent += bytes.len() as u64;
            });
            bytes
        };
        let sent = match (&self.shared.wire, peer) {
            (Wire::Udp { socket, .. }, Some(peer)) => socket
                .try_send_to(&bytes, peer)
                .map(|_| ())
                .map_err(|e| (format!("send to {peer}"), e)),
            (Wire::Stream { out, .. }, _) => out
                .send(bytes)
                .map_err(|_| ("stream writer".to_string(), std::io::Error::other("closed"))),
            (Wire::Udp { .. }, None) => Err(("send".into(), std::io::Error::other("no peer"))),
        };
        sent.map_err(|(what, source)| {
            lock(&self.shared.stats).send_errors += 1;
            LinkError::Socket { what, source }
        })
    }

    /// The GCS HEARTBEAT mavid sends at 1 Hz (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID).
    pub fn gcs_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// Spawn the 1 Hz heartbeat task; it stops when `stop` becomes true.
    pub fn spawn_heartbeat(
        &self,
        stop: tokio::sync::watch::Receiver<bool>,
    ) -> tokio::task::JoinHandle<()> {
        let link = self.clone();
        let mut stop = stop;
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = tick.tick() => {
                        match link.send(&Link::gcs_heartbeat()) {
                            Ok(()) | Err(LinkError::NoPeer) => {}
                            Err(e) => tracing::warn!("heartbeat: {e}"),
                        }
                    }
                    r = stop.changed() => {
                        if r.is_err() || *stop.borrow() { break; }
                    }
                }
            }
        })
    }

    /// Send COMMAND_LONG `command` with `params` to the target and wait for its COMMAND_ACK,
    /// retrying `tries` times with `timeout` each (confirmation counts up). `IN_PROGRESS` keeps
    /// waiting; anything but `ACCEPTED` is [`LinkError::Refused`].
    pub async fn command_long(
        &self,
        command: MavCmd,
        params: [f32; 7],
        tries: u32,
        timeout: Duration,
    ) -> Result<(), LinkError> {
        let (ts, tc) = self.target().unwrap_or((1, 1));
        let name = format!("{command:?}");
        let mut acks = self.shared.acks.subscribe();
        for confirmation in 0..tries {
            let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system: ts,
                target_component: tc,
                confirmation: confirmation.min(255) as u8,
            });
            self.send(&msg)?;
            let deadline = tokio::time::Instant::now() + timeout;
            loop {
                match tokio::time::timeout_at(deadline, acks.recv()).await {
                    Err(_) => break,
                    Ok(Err(broadcast::error::RecvError::Lagged(_))) => continue,
                    Ok(Err(broadcast::error::RecvError::Closed)) => return Err(LinkError::Closed),
                    Ok(Ok((c, result))) if c == command as u32 => match result {
                        0 => return Ok(()),
                        5 => continue,
                        r => {
                            return Err(LinkError::Refused {
                                command: name,
                                result: r,
                                meaning: mav_result_name(r),
                            });
                        }
                    },
                    Ok(Ok(_)) => continue,
                }
            }
        }
        Err(LinkError::NoAck {
            command: name,
            tries,
            timeout_s: timeout.as_secs_f64(),
        })
    }

    async fn receive_loop(self, tx: mpsc::UnboundedSender<Received>) {
        let Wire::Udp { socket, peer } = &self.shared.wire else {
            return;
        };
        let mut buf = vec![0u8; 65536];
        loop {
            if self.shared.closed.load(Ordering::SeqCst) {
                break;
            }
            let r =
                tokio::time::timeout(Duration::from_millis(200), socket.recv_from(&mut buf)).await;
            let (n, from) = match r {
                Err(_) => continue,
                Ok(Ok(v)) => v,
                Ok(Err(e)) => {
                    // ICMP port unreachable etc. on a connected-less UDP socket: keep going.
                    tracing::debug!("recv: {e}");
                    tokio::time::sleep(Duration::from_millis(5)).await;
                    continue;
                }
            };
            let at = Instant::now();
            {
                let mut st = lock(&self.shared.stats);
                st.datagrams_received += 1;
                st.bytes_received += n as u64;
            }
            if matches!(self.shared.config.address, Address::UdpIn(_)) {
                *lock(peer) = Some(from);
            }
            for d in decode_datagram(&buf[..n], self.shared.verify.as_ref()) {
                if let Some(r) = self.accept(d, at) {
                    if tx.send(r).is_err() {
                        // Nobody listens any more; keep counting and logging anyway.
                    }
                }
            }
        }
    }

    /// RADIO_STATUS from a telemetry radio (a SiK radio sends it as system 51, component 68),
    /// whatever the target: logged, counted in `radio_status_received`, forwarded.
    fn accept_radio(
        &self,
        header: MavHeader,
        msg: MavMessage,
        bytes: &[u8],
        at: Instant,
    ) -> Received {
        let mut index = 0;
        self.log_frame(bytes, |st| {
            st.radio_status_received += 1;
            index = st.frames_received;
        });
        let sys = header.system_id.min(255) as u8;
        let telemetry = decode(sys, header.component_id, &msg);
        Received {
            at,
            header,
            msg,
            telemetry,
            index,
        }
    }

    /// The receiver of a byte stream (TCP, serial): cut into frames, resynchronising after
    /// garbage; after a disconnect, reconnect (`tcp:`), accept the next client (`tcpin:`) or
    /// reopen the port, until the link is closed.
    async fn stream_loop(self, first: StreamStart, tx: mpsc::UnboundedSender<Received>) {
        let Wire::Stream { connected, .. } = &self.shared.wire else {
            return;
        };
        let StreamStart {
            mut opener,
            mut stream,
            out,
        } = first;
        let closed = || self.shared.closed.load(Ordering::SeqCst);
        loop {
            let s = match stream.take() {
                Some(s) => s,
                None => match opener.reopen(&closed).await {
                    Some(s) => s,
                    None => break,
                },
            };
            let mut decoder = StreamDecoder::new();
            connected.store(true, Ordering::SeqCst);
            super::transport::pump_stream(s, out.clone(), &closed, |bytes| {
                let at = Instant::now();
                {
                    let mut st = lock(&self.shared.stats);
                    st.datagrams_received += 1;
                    st.bytes_received += bytes.len() as u64;
                }
                for d in decoder.push(bytes, self.shared.verify.as_ref()) {
                    if let Some(r) = self.accept(d, at) {
                        let _ = tx.send(r);
                    }
                }
            })
            .await;
            connected.store(false, Ordering::SeqCst);
            if closed() {
                break;
            }
            tracing::warn!("link {} down; reconnecting", self.shared.config.address);
        }
    }

    fn accept(&self, d: Decoded, at: Instant) -> Option<Received> {
        let (header, msg, bytes) = {
            let mut st = lock(&self.shared.stats);
            match d {
                Decoded::Message {
                    header, msg, bytes, ..
                } => (header, *msg, bytes),
                Decoded::BadCrc { .. } => {
                    st.crc_errors += 1;
                    return None;
                }
                Decoded::UnknownMessage { bytes, .. } => {
                    drop(st);
                    self.log_frame(&bytes, |st| st.unknown_messages += 1);
                    return None;
                }
                Decoded::BadPayload { .. } => {
                    st.bad_payloads += 1;
                    return None;
                }
                Decoded::Unsigned { .. } => {
                    st.unsigned_rejected += 1;
                    return None;
                }
                Decoded::BadSignature { .. } => {
                    st.bad_signatures += 1;
                    return None;
                }
                Decoded::Truncated => {
                    st.truncated += 1;
                    return None;
                }
                Decoded::Skipped { bytes } => {
                    st.garbage_bytes += bytes as u64;
                    return None;
                }
            }
        };
        if let MavMessage::RADIO_STATUS(_) = &msg {
            return Some(self.accept_radio(header, msg, &bytes, at));
        }
        let sys = header.system_id.min(255) as u8;
        let comp = header.component_id;
        // Choose the target: the first autopilot heartbeat (not a GCS, not INVALID).
        {
            let mut target = lock(&self.shared.target);
            match *target {
                None => {
                    if let MavMessage::HEARTBEAT(h) = &msg {
                        if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                            && h.mavtype != MavType::MAV_TYPE_GCS
                        {
                            *target = Some((sys, comp));
                        }
                    }
                }
                Some((s, 0)) if s == sys => {
                    if let MavMessage::HEARTBEAT(h) = &msg {
                        if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID {
                            *target = Some((sys, comp));
                        }
                    }
                }
                _ => {}
            }
            match *target {
                Some((s, _)) if s == sys => {}
                Some(_) => {
                    drop(target);
                    self.log_frame(&bytes, |st| st.other_systems_ignored += 1);
                    return None;
                }
                None => {
                    drop(target);
                    self.log_frame(&bytes, |st| st.before_target_ignored += 1);
                    return None;
                }
            }
        }
        let mut index = 0;
        {
            let mut seqs = lock(&self.shared.last_seq);
            let gap = seqs
                .insert((sys, comp), header.sequence)
                .map(|prev| header.sequence.wrapping_sub(prev).wrapping_sub(1))
                // A gap of more than half the sequence space is a reordering or restart.
                .filter(|g| *g < 128)
                .unwrap_or(0);
            self.log_frame(&bytes, |st| {
                st.frames_received += 1;
                st.packets_lost += u64::from(gap);
                index = st.frames_received;
            });
        }
        let telemetry = decode(sys, comp, &msg);
        if let Some(Telemetry::CommandAck { command, result }) = telemetry {
            let _ = self.shared.acks.send((command, result));
        }
        Some(Received {
            at,
            header,
            msg,
            telemetry,
            index,
        })
    }
}

/// What the stream receiver starts from.
struct StreamStart {
    opener: Opener,
    stream: Option<Box<dyn super::transport::ByteStream>>,
    out: Arc<tokio::sync::Mutex<mpsc::UnboundedReceiver<Vec<u8>>>>,
}

/// The wire of `address`, and for a byte stream what its receiver starts from.
async fn open_wire(address: &Address) -> Result<(Wire, Option<StreamStart>), LinkError> {
    let udp = |bind: SocketAddr, peer: Option<SocketAddr>| async move {
        let socket = UdpSocket::bind(bind).await.map_err(|e| LinkError::Socket {
            what: format!("bind {bind}"),
            source: e,
        })?;
        Ok::<_, LinkError>((
            Wire::Udp {
                socket,
                peer: Mutex::new(peer),
            },
            None,
        ))
    };
    match address {
        Address::UdpIn(a) => udp(*a, None).await,
        Address::UdpOut(a) => {
            let any: SocketAddr = if a.is_ipv4() {
                SocketAddr::from(([0, 0, 0, 0], 0))
            } else {
                SocketAddr::from(([0u16; 8], 0))
            };
            udp(any, Some(*a)).await
        }
        _ => {
            let (opener, stream, local) = super::transport::open_first(address).await?;
            let (out_tx, out_rx) = mpsc::unbounded_channel();
            let wire = Wire::Stream {
                out: out_tx,
                connected: AtomicBool::new(false),
                local,
            };
            let start = StreamStart {
                opener,
                stream,
                out: Arc::new(tokio::sync::Mutex::new(out_rx)),
            };
            Ok((wire, Some(start)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signing_key_files() {
        let dir = std::env::temp_dir().join(format!("mavid-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let hex = dir.join("hex");
        std::fs::write(&hex, format!("{}\n", "ab".repeat(32))).unwrap();
        assert_eq!(SigningKey::from_file(&hex).unwrap().key, [0xAB; 32]);
        let raw = dir.join("raw");
        std::fs::write(&raw, [7u8; 32]).unwrap();
        assert_eq!(SigningKey::from_file(&raw).unwrap().key, [7; 32]);
        let bad = dir.join("bad");
        std::fs::write(&bad, "short").unwrap();
        let e = SigningKey::from_file(&bad).unwrap_err().to_string();
        assert!(e.contains("64 hex digits"), "{e}");
        assert!(SigningKey::from_file(&dir.join("missing")).is_err());
    }

    #[tokio::test]
    async fn sequence_gaps_are_counted_as_lost() {
        use mavlink::dialects::ardupilotmega::ATTITUDE_DATA;
        let (link, mut rx) = Link::open(LinkConfig::new(Address::UdpIn(
            "127.0.0.1:0".parse().unwrap(),
        )))
        .await
        .unwrap();
        let to = link.local_addr().unwrap();
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let hb = HEARTBEAT_DATA {
            custom_mode: 20,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        };
        let h = |seq| MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        tx.send_to(&encode(h(0), &MavMessage::HEARTBEAT(hb), None), to)
            .unwrap();
        for seq in [1u8, 2, 5, 6] {
            let m = MavMessage::ATTITUDE(ATTITUDE_DATA::default());
            tx.send_to(&encode(h(seq), &m, None), to).unwrap();
        }
        // Another system is ignored, and a corrupt frame counted.
        let other = MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 0,
        };
        tx.send_to(
            &encode(other, &MavMessage::ATTITUDE(ATTITUDE_DATA::default()), None),
            to,
        )
        .unwrap();
        let mut bad = encode(h(7), &MavMessage::ATTITUDE(ATTITUDE_DATA::default()), None);
        bad[12] ^= 1;
        tx.send_to(&bad, to).unwrap();
        for _ in 0..5 {
            tokio::time::timeout(Duration::from_secs(2), rx.recv())
                .await
                .unwrap()
                .unwrap();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        let s = link.stats();
        assert_eq!(s.frames_received, 5);
        assert_eq!(s.packets_lost, 2);
        assert_eq!(s.other_systems_ignored, 1);
        assert_eq!(s.crc_errors, 1);
        assert_eq!(link.target(), Some((1, 1)));
        link.close();
    }

    #[tokio::test]
    async fn a_tcp_stream_counts_and_logs_as_udp_does() {
        use mavlink::dialects::ardupilotmega::ATTITUDE_DATA;
        use std::io::Write;
        let (link, mut rx) = Link::open(LinkConfig::new(Address::TcpServer(
            "127.0.0.1:0".parse().unwrap(),
        )))
        .await
        .unwrap();
        let dir = std::env::temp_dir().join(format!("mavid-tcp-tlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.tlog");
        link.attach_tlog(TlogWriter::create(&path).unwrap());
        let to = link.local_addr().unwrap();
        let h = |seq| MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 20,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let att = MavMessage::ATTITUDE(ATTITUDE_DATA::default());
        // Garbage first, a gap of two, another system, a corrupt frame, garbage between frames.
        let mut good = vec![encode(h(0), &hb, None)];
        let mut stream = vec![0x11, 0x22, 0x33];
        stream.extend(&good[0]);
        for seq in [1u8, 2, 5, 6] {
            let f = encode(h(seq), &att, None);
            stream.extend(&f);
            good.push(f);
            stream.push(0x00);
        }
        let other = MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 0,
        };
        stream.extend(encode(other, &att, None));
        let mut bad = encode(h(7), &att, None);
        bad[12] ^= 1;
        stream.extend(&bad);
        let last = encode(h(8), &att, None);
        stream.extend(&last);
        good.push(last);
        let mut tcp = std::net::TcpStream::connect(to).unwrap();
        for piece in stream.chunks(5) {
            tcp.write_all(piece).unwrap();
        }
        for _ in 0..6 {
            tokio::time::timeout(Duration::from_secs(5), rx.recv())
                .await
                .unwrap()
                .unwrap();
        }
        let (tlog, s) = link.detach_tlog();
        drop(tlog);
        assert_eq!(s.frames_received, 6);
        assert_eq!(s.packets_lost, 2 + 1); // 2..5, and 6..8 around the corrupt 7
        assert_eq!(s.other_systems_ignored, 1);
        assert_eq!(s.crc_errors, 1);
        assert!(s.garbage_bytes >= 3 + 4, "{s:?}");
        assert_eq!(s.bytes_received, stream.len() as u64);
        // The tlog holds the frames byte-exact: 8-byte time, then the frame.
        let bytes = std::fs::read(&path).unwrap();
        let mut at = 0;
        let mut logged = Vec::new();
        while at < bytes.len() {
            let len = match bytes[at + 8] {
                0xFD => 12 + bytes[at + 9] as usize,
                _ => 8 + bytes[at + 9] as usize,
            };
            logged.push(bytes[at + 8..at + 8 + len].to_vec());
            at += 8 + len;
        }
        let from_target: Vec<_> = logged.into_iter().filter(|f| f[5] == 1).collect();
        assert_eq!(from_target, good);
        link.close();
    }
}
