//! The simulator over a byte stream instead of UDP datagrams: a TCP server (as ArduPilot SITL's
//! port 5760), a TCP client, or a stream handed in (a serial port, one end of a pty pair).
//! Bytes read are cut into frames ([`Framer`]); frames sent go through a writer task, through
//! a transmit buffer drained at baud / 10 bytes per wall second when the stream has a baud
//! rate (what does not fit is dropped, as an autopilot's UART does).

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;

use super::EndpointError;

/// A byte stream the simulator can talk over.
pub trait ByteStream: AsyncRead + AsyncWrite + Send + Unpin {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin> ByteStream for T {}

/// A byte stream handed to the simulator (taken once, when it starts).
#[derive(Clone)]
pub struct SharedStream(Arc<Mutex<Option<Box<dyn ByteStream>>>>);

impl SharedStream {
    /// Wrap `stream` (e.g. a `tokio_serial::SerialStream`, a pty master, a `tokio::io::duplex`
    /// end).
    pub fn new(stream: impl ByteStream + 'static) -> SharedStream {
        SharedStream(Arc::new(Mutex::new(Some(Box::new(stream)))))
    }

    fn take(&self) -> Option<Box<dyn ByteStream>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}

impl std::fmt::Debug for SharedStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SharedStream")
    }
}

/// How the simulator meets its ground station.
#[derive(Debug, Clone, Default)]
pub enum SimTransport {
    /// UDP on `listen`; telemetry to `out` and to every sender.
    #[default]
    Udp,
    /// A TCP server on `listen`, one client at a time (the next is accepted after a disconnect).
    TcpServer,
    /// A TCP client of this server, reconnecting every second until it answers.
    TcpClient(SocketAddr),
    /// This byte stream (a serial port, a pty); `baud`: its rate, which limits what is sent.
    Stream {
        /// The stream.
        stream: SharedStream,
        /// Bits per second (8N1: baud / 10 bytes per second), `None`: unlimited.
        baud: Option<u32>,
    },
}

impl SimTransport {
    /// The baud rate of a handed-in stream.
    pub fn baud(&self) -> Option<u32> {
        match self {
            SimTransport::Stream { baud, .. } => *baud,
            _ => None,
        }
    }
}

/// Free space of the transmit buffer of a baud-limited stream, bytes.
pub const TX_BUFFER: f64 = 1024.0;

/// Where the next stream comes from.
enum Source {
    Listener(TcpListener),
    Client(SocketAddr),
    Once(Option<Box<dyn ByteStream>>),
}

/// A running stream transport: bytes in, frames out.
pub(super) struct StreamIo {
    /// Chunks of bytes read.
    pub(super) incoming: Option<mpsc::UnboundedReceiver<Vec<u8>>>,
    out: mpsc::UnboundedSender<Vec<u8>>,
    connected: Arc<AtomicBool>,
    /// The TCP listener's address (server), else the configured listen address.
    pub(super) local_addr: SocketAddr,
    bytes_per_s: Option<f64>,
    bucket: f64,
    refilled: Instant,
}

impl StreamIo {
    /// Bind, connect or take the stream and start its task.
    pub(super) async fn start(
        transport: &SimTransport,
        listen: SocketAddr,
    ) -> Result<StreamIo, EndpointError> {
        let (source, local_addr) = match transport {
            SimTransport::TcpServer => {
                let l = TcpListener::bind(listen)
                    .await
                    .map_err(|source| EndpointError::Bind {
                        addr: listen,
                        source,
                    })?;
                let a = l.local_addr()?;
                (Source::Listener(l), a)
            }
            SimTransport::TcpClient(to) => (Source::Client(*to), listen),
            SimTransport::Stream { stream, .. } => {
                let s = stream.take().ok_or_else(|| {
                    EndpointError::Config("the stream was already used by a simulator".into())
                })?;
                (Source::Once(Some(s)), listen)
            }
            SimTransport::Udp => {
                return Err(EndpointError::Config("UDP is not a byte stream".into()))
            }
        };
        let (in_tx, in_rx) = mpsc::unbounded_channel();
        let (out_tx, out_rx) = mpsc::unbounded_channel();
        let connected = Arc::new(AtomicBool::new(false));
        tokio::spawn(run(source, in_tx, out_rx, connected.clone()));
        let bytes_per_s = transport.baud().map(|b| f64::from(b) / 10.0);
        Ok(StreamIo {
            incoming: Some(in_rx),
            out: out_tx,
            connected,
            local_addr,
            bytes_per_s,
            bucket: TX_BUFFER,
            refilled: Instant::now(),
        })
    }

    /// Whether a frame of `len` bytes fits the transmit buffer now (always on an unlimited
    /// stream; never while disconnected).
    pub(super) fn has_room(&mut self, len: usize) -> bool {
        if !self.connected.load(Ordering::SeqCst) {
            return false;
        }
        self.refill();
        self.bytes_per_s.is_none() || len as f64 <= self.bucket
    }

    fn refill(&mut self) {
        if let Some(rate) = self.bytes_per_s {
            let now = Instant::now();
            let dt = now.duration_since(self.refilled).as_secs_f64();
            self.refilled = now;
            self.bucket = (self.bucket + dt * rate).min(TX_BUFFER);
        }
    }

    /// Queue one frame; false when it was dropped (not connected, or no room in the transmit
    /// buffer of a baud-limited stream).
    pub(super) fn send(&mut self, bytes: &[u8]) -> bool {
        if !self.connected.load(Ordering::SeqCst) {
            return false;
        }
        self.refill();
        if self.bytes_per_s.is_some() {
            if (bytes.len() as f64) > self.bucket {
                return false;
            }
            self.bucket -= bytes.len() as f64;
        }
        self.out.send(bytes.to_vec()).is_ok()
    }

    /// Queue one frame outside the transmit buffer (the radio's own RADIO_STATUS, which the
    /// radio injects itself); false when not connected.
    pub(super) fn send_direct(&mut self, bytes: &[u8]) -> bool {
        self.connected.load(Ordering::SeqCst) && self.out.send(bytes.to_vec()).is_ok()
    }

    /// Free transmit buffer, % (100 on an unlimited stream).
    pub(super) fn txbuf_pct(&self) -> u8 {
        (100.0 * self.bucket / TX_BUFFER).clamp(0.0, 100.0) as u8
    }

    /// Whether the stream has a baud rate (and so a radio that reports RADIO_STATUS).
    pub(super) fn has_baud(&self) -> bool {
        self.bytes_per_s.is_some()
    }
}

/// The stream's task: get a stream, read it into `in_tx` and write `out_rx` to it, until it
/// ends; then the next one (a server's next client, a client's reconnection), or stop.
async fn run(
    mut source: Source,
    in_tx: mpsc::UnboundedSender<Vec<u8>>,
    out_rx: mpsc::UnboundedReceiver<Vec<u8>>,
    connected: Arc<AtomicBool>,
) {
    let out_rx = Arc::new(tokio::sync::Mutex::new(out_rx));
    loop {
        let stream: Box<dyn ByteStream> = match &mut source {
            Source::Listener(l) => match l.accept().await {
                Ok((s, _)) => {
                    let _ = s.set_nodelay(true);
                    Box::new(s)
                }
                Err(_) => {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            Source::Client(to) => match TcpStream::connect(*to).await {
                Ok(s) => {
                    let _ = s.set_nodelay(true);
                    Box::new(s)
                }
                Err(_) => {
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    if in_tx.is_closed() {
                        return;
                    }
                    continue;
                }
            },
            Source::Once(s) => match s.take() {
                Some(s) => s,
                None => return,
            },
        };
        let (mut reader, mut writer) = tokio::io::split(stream);
        let rx = out_rx.clone();
        let writer_task = tokio::spawn(async move {
            let mut rx = rx.lock().await;
            while let Some(b) = rx.recv().await {
                if writer.write_all(&b).await.is_err() {
                    break;
                }
            }
        });
        connected.store(true, Ordering::SeqCst);
        let mut buf = vec![0u8; 4096];
        loop {
            match reader.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if in_tx.send(buf[..n].to_vec()).is_err() {
                        break;
                    }
                }
            }
        }
        connected.store(false, Ordering::SeqCst);
        writer_task.abort();
        if in_tx.is_closed() {
            return;
        }
    }
}

/// Cuts a byte stream into MAVLink frames by their header lengths, skipping bytes before a
/// start byte (the frames' CRC and signature are checked by the codec).
#[derive(Debug, Default)]
pub(super) struct Framer {
    buf: Vec<u8>,
    /// Bytes skipped while looking for a start byte.
    pub(super) skipped: u64,
}

impl Framer {
    /// Add `bytes`; return the whole frames now buffered.
    pub(super) fn push(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        self.buf.extend_from_slice(bytes);
        let mut frames = Vec::new();
        let mut i = 0;
        while i < self.buf.len() {
            let d = &self.buf[i..];
            let len = match d[0] {
                0xFD if d.len() >= 3 => {
                    if d[2] & !0x01 != 0 {
                        i += 1;
                        self.skipped += 1;
                        continue;
                    }
                    12 + d[1] as usize + if d[2] & 0x01 != 0 { 13 } else { 0 }
                }
                0xFE if d.len() >= 2 => 8 + d[1] as usize,
                0xFD | 0xFE => break,
                _ => {
                    i += 1;
                    self.skipped += 1;
                    continue;
                }
            };
            if d.len() < len {
                break;
            }
            frames.push(d[..len].to_vec());
            i += len;
        }
        self.buf.drain(..i);
        frames
    }
}
