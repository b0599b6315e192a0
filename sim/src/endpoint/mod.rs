//! The MAVLink vehicle: a [`FlightStack`] driven in simulated time over a real UDP socket, a
//! TCP connection or a serial port.
//!
//! Start it in-process with [`spawn`] (returns a [`SimHandle`] with the bound address) or
//! run it to completion with [`run`] and a shutdown future. `mavid sim` is a thin wrapper.
//!
//! Time: the simulation runs `speed` × faster than the wall clock. Every timestamp
//! (`time_boot_ms`, SYSTEM_TIME, TIMESYNC), stream rate, timeout (GUID_TIMEOUT, PX4 offboard
//! loss) and link delay is in simulated time. Received messages take effect at the simulated
//! time at which they are read (the loop runs in ticks of 1 ms of wall time).
//!
//! Where it sends: over UDP (the default) to `out` (default 127.0.0.1:14550) and to every
//! address a valid MAVLink frame arrived from (like a SITL serial port with `--out`, plus
//! `udpin` reply semantics); or over a byte stream ([`SimTransport`]): a TCP server on
//! `listen` (as ArduPilot SITL's port 5760), a TCP client, or a serial port / pty handed in. A
//! stream with a baud rate is sent no more than baud / 10 bytes per wall second: a telemetry
//! stream that does not fit a 1 KiB transmit buffer waits, longest-waiting first (as
//! ArduPilot's deferred-message scheduler), an answer that does not fit waits ahead of the
//! streams for up to 0.5 s and is then dropped, and a SiK-like radio (system 51, component 68) reports
//! RADIO_STATUS every wall second.

pub mod stack;
mod stream;
pub mod wire;

pub use stream::{SharedStream, SimTransport};

use std::collections::VecDeque;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use mavlink::dialects::ardupilotmega::MavMessage;
use tokio::net::UdpSocket;
use tokio::sync::{oneshot, watch};

use crate::airframe::{Airframe, AirframeError};
use crate::rng::Rng;
use crate::vehicle::{Environment, Quadrotor, CONTROL_DT};
pub use stack::{FlightStack, Personality, StackStats, VehicleSnapshot};
pub use wire::DecodeStats;

/// Errors of the endpoint.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    /// The listen address could not be bound.
    #[error("cannot bind UDP {addr} (is it a local address? is another simulator or GCS using it? pick another --listen port, or 0)")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A setting is impossible.
    #[error("invalid simulator setting: {0}")]
    Config(String),
    /// The airframe or environment is invalid.
    #[error(transparent)]
    Airframe(#[from] AirframeError),
    /// Socket failure while running.
    #[error("UDP socket error: {0}")]
    Io(#[from] std::io::Error),
}

/// Link impairments applied to what the vehicle sends and receives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkFaults {
    /// Probability 0..1 that a datagram is dropped (each direction).
    pub loss: f64,
    /// Extra latency of every datagram, simulated ms (each direction).
    pub delay_ms: f64,
    /// Probability 0..1 that a datagram is delivered twice (each direction).
    pub duplicate: f64,
}

/// Faults scheduled in simulated time (for flight tests).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultSchedule {
    /// Cut the link (stop sending and receiving) at this simulated time, s.
    pub cut_link_at: Option<f64>,
    /// How long the cut lasts, s (None = until the end).
    pub cut_link_for: Option<f64>,
    /// Simulated pilot mode change at this simulated time, s (ArduPilot → STABILIZE,
    /// PX4 → POSCTL); setpoints are ignored from then on.
    pub pilot_mode_change_at: Option<f64>,
}

/// MAVLink 2 signing settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Signing {
    /// The 32-byte secret key.
    pub key: [u8; 32],
    /// Link id written into outgoing signatures.
    pub link_id: u8,
    /// Accept unsigned incoming frames too.
    pub allow_unsigned: bool,
}

/// Everything the endpoint needs.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Where telemetry goes (None: only to whoever sends to us).
    pub out: Option<SocketAddr>,
    /// Address to bind (port 0 = any free port; see [`SimHandle::local_addr`]).
    pub listen: SocketAddr,
    /// Autopilot personality.
    pub personality: Personality,
    /// Simulated seconds per wall second (> 0).
    pub speed: f64,
    /// Seed of noise, gusts and link faults.
    pub seed: u64,
    /// Sensor noise on.
    pub noise: bool,
    /// Gust intensity, m/s (see [`Environment::gust_std`]).
    pub wind: f64,
    /// Link impairments.
    pub faults: LinkFaults,
    /// Scheduled faults.
    pub schedule: FaultSchedule,
    /// Optional signing.
    pub signing: Option<Signing>,
    /// The airframe.
    pub airframe: Airframe,
    /// MAVLink system id (default 1).
    pub system_id: u8,
    /// MAVLink component id (default 1, MAV_COMP_ID_AUTOPILOT1).
    pub component_id: u8,
    /// UDP (default) or a byte stream.
    pub transport: SimTransport,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            out: Some(SocketAddr::from(([127, 0, 0, 1], 14550))),
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            personality: Personality::ArduPilot,
            speed: 1.0,
            seed: 1,
            noise: false,
            wind: 0.0,
            faults: LinkFaults::default(),
            schedule: FaultSchedule::default(),
            signing: None,
            airframe: Airframe::default(),
            system_id: 1,
            component_id: 1,
            transport: SimTransport::Udp,
        }
    }
}

impl SimConfig {
    /// Check the settings once; [`spawn`] and [`run`] call it.
    pub fn validate(&self) -> Result<(), EndpointError> {
        let bad = |m: String| Err(EndpointError::Config(m));
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 10_000.0) {
            return bad(format!("speed {} must be within (0, 10000]", self.speed));
        }
        for (name, p) in [
            ("loss", self.faults.loss),
            ("duplicate", self.faults.duplicate),
        ] {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return bad(format!("{name} probability {p} must be within 0..1"));
            }
        }
        if !(self.faults.delay_ms.is_finite() && (0.0..=60_000.0).contains(&self.faults.delay_ms)) {
            return bad(format!(
                "delay {} ms must be within 0..60000",
                self.faults.delay_ms
            ));
        }
        for (name, t) in [
            ("cut-link-at", self.schedule.cut_link_at),
            ("cut-link-for", self.schedule.cut_link_for),
            ("pilot-mode-change-at", self.schedule.pilot_mode_change_at),
        ] {
            if let Some(t) = t {
                if !(t.is_finite() && t >= 0.0) {
                    return bad(format!("{name} {t} s must be a finite time >= 0"));
                }
            }
        }
        if self.system_id == 0 {
            return bad("system id 0 is the broadcast id; use 1..255".into());
        }
        self.airframe.validate()?;
        if !(self.wind.is_finite() && self.wind >= 0.0) {
            return bad(format!("wind {} m/s must be >= 0", self.wind));
        }
        Ok(())
    }
}

/// What the link did, returned when the endpoint stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct LinkStats {
    /// Datagrams sent (including duplicates).
    pub sent: u64,
    /// Datagrams received.
    pub received: u64,
    /// Outgoing datagrams dropped by the loss fault or the cut link.
    pub dropped_out: u64,
    /// Incoming datagrams dropped by the loss fault or the cut link.
    pub dropped_in: u64,
    /// Datagrams duplicated (either direction).
    pub duplicated: u64,
    /// Send errors (socket buffer full, unreachable).
    pub send_errors: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Frames dropped because a baud-limited stream's transmit buffer was full (or the stream
    /// not connected): answers and other one-off messages.
    pub tx_overflow: u64,
    /// Passes in which a due telemetry stream waited for room in a baud-limited transmit
    /// buffer (or for a connection); it is sent at a later pass, not dropped.
    pub tx_deferred: u64,
    /// Decoding counters.
    pub decode: DecodeStats,
    /// Flight-stack counters.
    pub stack: StackStats,
    /// Simulated time at the end, s.
    pub sim_time: f64,
    /// Wall time run, s.
    pub wall_time: f64,
}

/// A running endpoint.
#[derive(Debug)]
pub struct SimHandle {
    local_addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<Result<LinkStats, EndpointError>>,
    snapshot: watch::Receiver<VehicleSnapshot>,
}

impl SimHandle {
    /// The bound UDP address (the real port when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Latest ground-truth snapshot (updated every 10 ms of simulated time).
    pub fn snapshot(&self) -> VehicleSnapshot {
        *self.snapshot.borrow()
    }

    /// A receiver of snapshots, to wait for conditions.
    pub fn watch(&self) -> watch::Receiver<VehicleSnapshot> {
        self.snapshot.clone()
    }

    /// Stop the endpoint and return its link statistics.
    pub async fn shutdown(mut self) -> Result<LinkStats, EndpointError> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        match self.task.await {
            Ok(r) => r,
            Err(e) => Err(EndpointError::Config(format!("simulator task failed: {e}"))),
        }
    }
}

/// Bind the socket and start the endpoint on the current tokio runtime.
pub async fn spawn(config: SimConfig) -> Result<SimHandle, EndpointError> {
    config.validate()?;
    let io = Io::open(&config).await?;
    let local_addr = io.local_addr()?;
    let (stop_tx, stop_rx) = oneshot::channel();
    let sim = Sim::new(config, io)?;
    let snapshot = sim.snapshot_rx.clone();
    let task = tokio::spawn(async move {
        sim.run_loop(async {
            let _ = stop_rx.await;
        })
        .await
    });
    Ok(SimHandle {
        local_addr,
        stop: Some(stop_tx),
        task,
        snapshot,
    })
}

/// Run the endpoint until `shutdown` completes; `on_bound` is told the bound address first.
pub async fn run<F: Future<Output = ()>>(
    config: SimConfig,
    shutdown: F,
    on_bound: impl FnOnce(SocketAddr),
) -> Result<LinkStats, EndpointError> {
    config.validate()?;
    let io = Io::open(&config).await?;
    on_bound(io.local_addr()?);
    let sim = Sim::new(config, io)?;
    sim.run_loop(shutdown).await
}

/// The simulator's side of the link.
enum Io {
    Udp(Arc<UdpSocket>),
    Stream(stream::StreamIo),
}

impl Io {
    async fn open(cfg: &SimConfig) -> Result<Io, EndpointError> {
        Ok(match cfg.transport {
            SimTransport::Udp => Io::Udp(Arc::new(bind(cfg.listen).await?)),
            _ => Io::Stream(stream::StreamIo::start(&cfg.transport, cfg.listen).await?),
        })
    }

    fn local_addr(&self) -> Result<SocketAddr, EndpointError> {
        match self {
            Io::Udp(s) => Ok(s.local_addr()?),
            Io::Stream(s) => Ok(s.local_addr),
        }
    }
}

/// A datagram from the UDP socket, or never (a stream transport).
async fn recv_udp(
    socket: Option<Arc<UdpSocket>>,
    buf: &mut [u8],
) -> std::io::Result<(usize, SocketAddr)> {
    match socket {
        Some(s) => s.recv_from(buf).await,
        None => std::future::pending().await,
    }
}

/// Bytes from the stream transport, or never (UDP). `None`: the stream has ended for good.
async fn recv_stream(
    rx: &mut Option<tokio::sync::mpsc::UnboundedReceiver<Vec<u8>>>,
) -> Option<Vec<u8>> {
    match rx {
        Some(r) => r.recv().await,
        None => std::future::pending().await,
    }
}

async fn bind(addr: SocketAddr) -> Result<UdpSocket, EndpointError> {
    UdpSocket::bind(addr)
        .await
        .map_err(|source| EndpointError::Bind { addr, source })
}

/// System id of the simulated telemetry radio (SiK radios use 51, '3').
pub const RADIO_SYSTEM_ID: u8 = 51;

/// Wall time an answer waits for room in a baud-limited transmit buffer before it is dropped.
const ANSWER_WAIT: Duration = Duration::from_millis(500);
/// Component id of the simulated telemetry radio (SiK: 68, 'D').
pub const RADIO_COMPONENT_ID: u8 = 68;

struct Delayed {
    due: f64,
    bytes: Vec<u8>,
    dest: Option<SocketAddr>,
}

struct Sim {
    cfg: SimConfig,
    io: Io,
    framer: stream::Framer,
    radio: wire::Codec,
    last_radio: Instant,
    stack: FlightStack,
    codec: wire::Codec,
    rng: Rng,
    peers: Vec<SocketAddr>,
    out_q: VecDeque<Delayed>,
    in_q: VecDeque<Delayed>,
    stats: LinkStats,
    pilot_done: bool,
    snapshot_tx: watch::Sender<VehicleSnapshot>,
    snapshot_rx: watch::Receiver<VehicleSnapshot>,
    next_snapshot: f64,
    /// Reused buffer of the streams due in a step.
    due: Vec<(usize, MavMessage)>,
    /// Answers waiting for room in a baud-limited transmit buffer, with their deadline.
    answers: VecDeque<(Instant, MavMessage)>,
}

impl Sim {
    fn new(cfg: SimConfig, io: Io) -> Result<Self, EndpointError> {
        let env = Environment {
            seed: cfg.seed,
            noise: cfg.noise,
            gust_std: cfg.wind,
            mean_wind: [0.0; 3],
        };
        let quad = Quadrotor::new(cfg.airframe.clone(), env)?;
        let boot_unix_us = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0);
        let stack = FlightStack::new(
            cfg.personality,
            quad,
            cfg.system_id,
            cfg.component_id,
            boot_unix_us,
        );
        let signing = cfg
            .signing
            .as_ref()
            .map(|s| mavlink::SigningConfig::new(s.key, s.link_id, true, s.allow_unsigned));
        let allow_unsigned = cfg.signing.as_ref().is_none_or(|s| s.allow_unsigned);
        let codec = wire::Codec::new(cfg.system_id, cfg.component_id, signing, allow_unsigned);
        let (snapshot_tx, snapshot_rx) = watch::channel(stack.snapshot());
        Ok(Self {
            rng: Rng::new(cfg.seed ^ 0x5EED_11AC),
            peers: cfg.out.into_iter().collect(),
            cfg,
            io,
            framer: stream::Framer::default(),
            radio: wire::Codec::new(RADIO_SYSTEM_ID, RADIO_COMPONENT_ID, None, true),
            last_radio: Instant::now(),
            stack,
            codec,
            out_q: VecDeque::new(),
            in_q: VecDeque::new(),
            stats: LinkStats::default(),
            pilot_done: false,
            snapshot_tx,
            snapshot_rx,
            next_snapshot: 0.0,
            due: Vec::new(),
            answers: VecDeque::new(),
        })
    }

    fn now(&self) -> f64 {
        self.stack.quad.time()
    }

    fn link_cut(&self) -> bool {
        let t = self.now();
        match self.cfg.schedule.cut_link_at {
            Some(at) if t >= at => self.cfg.schedule.cut_link_for.is_none_or(|d| t < at + d),
            _ => false,
        }
    }

    async fn run_loop<F: Future<Output = ()>>(
        mut self,
        shutdown: F,
    ) -> Result<LinkStats, EndpointError> {
        let start = Instant::now();
        let mut tick = tokio::time::interval(Duration::from_millis(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut buf = vec![0u8; 65_536];
        let socket = match &self.io {
            Io::Udp(s) => Some(s.clone()),
            Io::Stream(_) => None,
        };
        let mut incoming = match &mut self.io {
            Io::Stream(s) => s.incoming.take(),
            Io::Udp(_) => None,
        };
        tokio::pin!(shutdown);
        // Send the first heartbeat at boot.
        self.emit_due_now();
        loop {
            tokio::select! {
                biased;
                _ = &mut shutdown => break,
                // The clock first, so a flood of datagrams cannot stall the simulation.
                _ = tick.tick() => {
                    let target = start.elapsed().as_secs_f64() * self.cfg.speed;
                    self.advance_to(target);
                    self.radio_status();
                }
                bytes = recv_stream(&mut incoming) => match bytes {
                    Some(b) => self.on_stream_bytes(&b),
                    None => incoming = None,
                },
                r = recv_udp(socket.clone(), &mut buf) => {
                    match r {
                        Ok((n, from)) => self.on_datagram(&buf[..n], from),
                        // ICMP port unreachable from a peer that is not listening (yet).
                        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused
                            || e.kind() == std::io::ErrorKind::ConnectionReset => {}
                        Err(e) => return Err(e.into()),
                    }
                }
            }
        }
        self.stats.sim_time = self.now();
        self.stats.wall_time = start.elapsed().as_secs_f64();
        self.stats.decode = self.codec.stats;
        self.stats.stack = self.stack.stats();
        Ok(self.stats)
    }

    fn emit_due_now(&mut self) {
        if let Some(hb) = self.stack.telemetry(0) {
            self.send(&hb);
        }
    }

    /// Bytes from a stream transport: each whole frame is handled as a datagram would be.
    fn on_stream_bytes(&mut self, bytes: &[u8]) {
        let from = self.cfg.listen;
        for frame in self.framer.push(bytes) {
            self.on_datagram(&frame, from);
        }
    }

    /// Once a wall second on a baud-limited stream: the radio's RADIO_STATUS (as a SiK radio
    /// reports it, system 51 component 68), `txbuf` the free share of the transmit buffer.
    fn radio_status(&mut self) {
        let Io::Stream(s) = &mut self.io else { return };
        if !s.has_baud() || self.last_radio.elapsed() < Duration::from_secs(1) {
            return;
        }
        self.last_radio = Instant::now();
        let msg = MavMessage::RADIO_STATUS(mavlink::dialects::ardupilotmega::RADIO_STATUS_DATA {
            rxerrors: 0,
            fixed: 0,
            rssi: 200,
            remrssi: 190,
            txbuf: s.txbuf_pct(),
            noise: 40,
            remnoise: 42,
        });
        let bytes = self.radio.encode(&msg);
        if s.send_direct(&bytes) {
            self.stats.sent += 1;
            self.stats.bytes_sent += bytes.len() as u64;
        }
    }

    fn on_datagram(&mut self, bytes: &[u8], from: SocketAddr) {
        self.stats.received += 1;
        if self.link_cut() || self.rng.chance(self.cfg.faults.loss) {
            self.stats.dropped_in += 1;
            return;
        }
        let copies = if self.rng.chance(self.cfg.faults.duplicate) {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        for _ in 0..copies {
            if self.cfg.faults.delay_ms > 0.0 {
                self.in_q.push_back(Delayed {
                    due: self.now() + self.cfg.faults.delay_ms * 1e-3,
                    bytes: bytes.to_vec(),
                    dest: Some(from),
                });
            } else {
                self.process(bytes, from);
            }
        }
    }

    fn process(&mut self, bytes: &[u8], from: SocketAddr) {
        let mut unknown = Vec::new();
        let msgs = self.codec.decode(bytes, &mut unknown);
        if (!msgs.is_empty() || !unknown.is_empty())
            && !self.peers.contains(&from)
            && self.peers.len() < 8
        {
            self.peers.push(from);
        }
        for u in unknown {
            if let Some(ack) = self.stack.unknown_command(&u) {
                let bytes = self.codec.encode_ack_for_raw_command(&ack, u.command);
                self.queue_bytes(bytes);
            }
        }
        for (h, m) in msgs {
            let replies = self.stack.handle(&h, &m);
            for r in replies {
                self.send(&r);
            }
        }
    }

    /// Send an answer (an ACK, a reply): one that finds no room in a baud-limited transmit
    /// buffer waits, ahead of the telemetry streams, for up to [`ANSWER_WAIT`] of wall time,
    /// then is dropped.
    fn send(&mut self, msg: &MavMessage) {
        if self.answers.is_empty() && self.try_send(msg) {
            return;
        }
        if matches!(self.io, Io::Stream(_)) {
            self.answers
                .push_back((Instant::now() + ANSWER_WAIT, msg.clone()));
        } else {
            self.stats.tx_overflow += 1;
        }
    }

    /// Send the waiting answers that fit, oldest first; drop the expired ones.
    fn flush_answers(&mut self) {
        while let Some((deadline, msg)) = self.answers.pop_front() {
            if Instant::now() > deadline {
                self.stats.tx_overflow += 1;
                continue;
            }
            if !self.try_send(&msg) {
                self.answers.push_front((deadline, msg));
                return;
            }
        }
    }

    /// Send `msg` if it fits; false (nothing sent) when a baud-limited stream's transmit
    /// buffer has no room for it.
    fn try_send(&mut self, msg: &MavMessage) -> bool {
        let bytes = self.codec.encode(msg);
        if let Io::Stream(s) = &mut self.io {
            // As an autopilot checks its UART's free space before sending a message: a message
            // that does not fit is not sent and uses no sequence number.
            if !s.has_room(bytes.len()) {
                self.codec.unsend();
                return false;
            }
        }
        self.queue_bytes(bytes);
        true
    }

    fn queue_bytes(&mut self, bytes: Vec<u8>) {
        if self.cfg.faults.delay_ms > 0.0 {
            self.out_q.push_back(Delayed {
                due: self.now() + self.cfg.faults.delay_ms * 1e-3,
                bytes,
                dest: None,
            });
        } else {
            self.transmit(&bytes);
        }
    }

    fn transmit(&mut self, bytes: &[u8]) {
        if self.link_cut() || self.rng.chance(self.cfg.faults.loss) {
            self.stats.dropped_out += 1;
            return;
        }
        let copies = if self.rng.chance(self.cfg.faults.duplicate) {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        for _ in 0..copies {
            match &mut self.io {
                Io::Udp(socket) => {
                    for peer in &self.peers {
                        match socket.try_send_to(bytes, *peer) {
                            Ok(_) => {
                                self.stats.sent += 1;
                                self.stats.bytes_sent += bytes.len() as u64;
                            }
                            Err(_) => self.stats.send_errors += 1,
                        }
                    }
                }
                Io::Stream(s) => {
                    if s.send(bytes) {
                        self.stats.sent += 1;
                        self.stats.bytes_sent += bytes.len() as u64;
                    } else {
                        self.stats.tx_overflow += 1;
                    }
                }
            }
        }
    }

    fn advance_to(&mut self, target: f64) {
        // Never fall more than 0.25 s of simulated time behind per tick (keeps the loop
        // responsive if the machine is slower than `speed` asks).
        let max_steps = ((0.25 / CONTROL_DT) as usize).max(1);
        let mut steps = 0;
        while self.now() + CONTROL_DT <= target && steps < max_steps {
            self.step_once();
            steps += 1;
        }
    }

    fn step_once(&mut self) {
        let now = self.now();
        while self.in_q.front().is_some_and(|d| d.due <= now) {
            if let Some(d) = self.in_q.pop_front() {
                let from = d.dest.unwrap_or(self.cfg.listen);
                self.process(&d.bytes, from);
            }
        }
        if !self.pilot_done
            && self
                .cfg
                .schedule
                .pilot_mode_change_at
                .is_some_and(|t| now >= t)
        {
            self.pilot_done = true;
            self.stack.pilot_mode_change();
        }
        let drop_rate = (10_000 * self.stats.dropped_in)
            .checked_div(self.stats.received)
            .unwrap_or(0) as u16;
        let errors = self.codec.stats.malformed + self.codec.stats.undecodable;
        self.stack.set_link_quality(errors, drop_rate);
        self.stack.advance();
        self.flush_answers();
        if !self.answers.is_empty() {
            return self.after_streams();
        }
        let mut due = std::mem::take(&mut self.due);
        self.stack.due(&mut due);
        for (i, m) in due.drain(..) {
            // A stream that does not fit stays due (and so do the ones after it) until the
            // buffer has room: the longest-waiting is first then.
            if !self.try_send(&m) {
                self.stats.tx_deferred += 1;
                break;
            }
            self.stack.sent(i);
        }
        due.clear();
        self.due = due;
        self.after_streams();
    }

    fn after_streams(&mut self) {
        let now = self.now();
        while self.out_q.front().is_some_and(|d| d.due <= now) {
            if let Some(d) = self.out_q.pop_front() {
                self.transmit(&d.bytes);
            }
        }
        if now >= self.next_snapshot {
            self.next_snapshot = now + 0.01;
            let _ = self.snapshot_tx.send(self.stack.snapshot());
        }
    }
}
