//! Where the vehicle is and how bytes reach it: the connection strings MAVProxy, pymavlink and
//! QGroundControl users write (`udpin:`, `udpout:`, `udp:`, `tcp:`, `tcpin:`, `serial:`, a bare
//! `DEVICE:BAUD`), parsed into an [`Address`], and the byte-stream side of a link (TCP client,
//! TCP server, serial port), run by one task per link.
//!
//! UDP keeps one frame per datagram ([`super::codec::decode_datagram`]); TCP and serial are byte
//! streams, cut into frames by [`super::codec::StreamDecoder`], which resynchronises on the next
//! start byte after garbage.

use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;

/// Baud rates accepted for `serial:` (the standard rates of a UART and a SiK radio's
/// `SERIAL_SPEED`).
pub const BAUD_RATES: [u32; 16] = [
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
    1000000, 1500000, 2000000,
];

/// Bits on the wire per byte of a serial link (8N1: start, 8 data, stop).
pub const BITS_PER_BYTE: f64 = 10.0;

/// Where the vehicle is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// Listen on this address; send to whoever sent the last datagram (`udpin:`, `udp:`).
    UdpIn(SocketAddr),
    /// Bind an ephemeral port and send to this address (`udpout:`).
    UdpOut(SocketAddr),
    /// Connect to a TCP server, e.g. ArduPilot SITL's port 5760 (`tcp:`, `tcpout:`).
    TcpClient(SocketAddr),
    /// Listen for one TCP client at a time (`tcpin:`).
    TcpServer(SocketAddr),
    /// A serial port (`serial:DEVICE:BAUD`, `DEVICE:BAUD`, `DEVICE,BAUD`), 8N1, no flow control.
    Serial {
        /// The device, e.g. `/dev/ttyUSB0`.
        device: String,
        /// Bits per second.
        baud: u32,
    },
}

/// Why a connection string was refused: the string and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot use connection {given:?}: {problem}; give udpin:HOST:PORT (listen, e.g. udpin:0.0.0.0:14550), udpout:HOST:PORT, tcp:HOST:PORT (e.g. SITL's tcp:127.0.0.1:5760), tcpin:HOST:PORT, or serial:DEVICE:BAUD (e.g. /dev/ttyUSB0:57600)")]
pub struct AddressError {
    /// The string given.
    pub given: String,
    /// What is wrong.
    pub problem: String,
}

fn socket_addr(given: &str, rest: &str) -> Result<SocketAddr, AddressError> {
    let bad = |problem: String| AddressError {
        given: given.to_string(),
        problem,
    };
    if let Ok(a) = rest.parse() {
        return Ok(a);
    }
    if !rest.contains(':') {
        return Err(bad(format!("{rest:?} has no port (HOST:PORT)")));
    }
    match rest.to_socket_addrs() {
        Ok(mut a) => a
            .next()
            .ok_or_else(|| bad(format!("{rest:?} resolves to no address"))),
        Err(e) => Err(bad(format!("{rest:?} is not HOST:PORT ({e})"))),
    }
}

fn serial(given: &str, rest: &str) -> Result<Address, AddressError> {
    let bad = |problem: String| AddressError {
        given: given.to_string(),
        problem,
    };
    let (device, baud) = rest
        .rsplit_once([':', ','])
        .ok_or_else(|| bad(format!("{rest:?} has no baud rate (DEVICE:BAUD)")))?;
    if device.is_empty() {
        return Err(bad("the device is empty".into()));
    }
    let baud: u32 = baud
        .parse()
        .map_err(|_| bad(format!("baud rate {baud:?} is not a number")))?;
    if !BAUD_RATES.contains(&baud) {
        return Err(bad(format!(
            "baud rate {baud} is not a standard rate ({})",
            BAUD_RATES.map(|b| b.to_string()).join(", ")
        )));
    }
    Ok(Address::Serial {
        device: device.to_string(),
        baud,
    })
}

impl Address {
    /// Parse a connection string: `udpin:HOST:PORT` (also `udp:`), `udpout:HOST:PORT`,
    /// `tcp:HOST:PORT` (also `tcpout:`), `tcpin:HOST:PORT`, `serial:DEVICE:BAUD`, or a bare
    /// `DEVICE:BAUD` / `DEVICE,BAUD` (a path starting with `/`, or `COMn`).
    pub fn parse(s: &str) -> Result<Address, AddressError> {
        let bad = |problem: &str| AddressError {
            given: s.to_string(),
            problem: problem.to_string(),
        };
        if s.starts_with('/') || s.to_ascii_uppercase().starts_with("COM") {
            return serial(s, s);
        }
        let (kind, rest) = s
            .split_once(':')
            .ok_or_else(|| bad("no kind of link before a ':'"))?;
        match kind {
            "udpin" | "udp" => Ok(Address::UdpIn(socket_addr(s, rest)?)),
            "udpout" => Ok(Address::UdpOut(socket_addr(s, rest)?)),
            "tcp" | "tcpout" => Ok(Address::TcpClient(socket_addr(s, rest)?)),
            "tcpin" => Ok(Address::TcpServer(socket_addr(s, rest)?)),
            "serial" => serial(s, rest),
            other => Err(bad(&format!("unknown kind of link {other:?}"))),
        }
    }

    /// Whether the link is a byte stream (TCP, serial) rather than datagrams.
    pub fn is_stream(&self) -> bool {
        !matches!(self, Address::UdpIn(_) | Address::UdpOut(_))
    }

    /// The link's capacity in bytes per second each way, when it has a known one (a serial
    /// port: baud / 10 for 8N1); `None` for UDP and TCP.
    pub fn capacity_bytes_per_s(&self) -> Option<f64> {
        match self {
            Address::Serial { baud, .. } => Some(f64::from(*baud) / BITS_PER_BYTE),
            _ => None,
        }
    }
}

impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Address::UdpIn(a) => write!(f, "udpin:{a}"),
            Address::UdpOut(a) => write!(f, "udpout:{a}"),
            Address::TcpClient(a) => write!(f, "tcp:{a}"),
            Address::TcpServer(a) => write!(f, "tcpin:{a}"),
            Address::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

/// A byte stream to the vehicle (a TCP connection or a serial port).
pub(crate) trait ByteStream: AsyncRead + AsyncWrite + Send + Unpin {}
impl<T: AsyncRead + AsyncWrite + Send + Unpin> ByteStream for T {}

/// How a stream link gets (and, after a disconnect, gets again) its byte stream.
pub(crate) enum Opener {
    /// Connect to this server; reconnect every second after a disconnect.
    Client(SocketAddr),
    /// Accept the next client.
    Server(TcpListener),
    /// The port opened by [`open_first`]; after an error it is reopened by path.
    Serial {
        /// Device path.
        device: String,
        /// Baud rate.
        baud: u32,
    },
}

/// Errors opening a stream link, with what to do about them.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The TCP server refused or did not answer.
    #[error("cannot connect to tcp:{addr}: {error} (is the vehicle, SITL or router listening there? SITL listens on 5760, MAVProxy's --out=tcpin:HOST:PORT makes a port)")]
    Connect {
        /// Server address.
        addr: SocketAddr,
        /// The OS error.
        error: std::io::Error,
    },
    /// The TCP listen address could not be bound.
    #[error("cannot listen on tcpin:{addr}: {error} (is the address local and the port free?)")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        error: std::io::Error,
    },
    /// A UDP address was given where a byte stream was expected.
    #[error("{0} is not a byte stream")]
    NotStream(String),
    /// The serial port could not be opened.
    #[error("cannot open serial port {device} at {baud} baud: {message} (check the device exists, e.g. ls /dev/serial/by-id, that you may open it: the dialout group, and that no other program such as MAVProxy or ModemManager holds it)")]
    Serial {
        /// Device path.
        device: String,
        /// Baud rate.
        baud: u32,
        /// The driver's words.
        message: String,
    },
}

fn open_serial(device: &str, baud: u32) -> Result<Box<dyn ByteStream>, OpenError> {
    let builder = tokio_serial::new(device, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None);
    tokio_serial::SerialStream::open(&builder)
        .map(|s| Box::new(s) as Box<dyn ByteStream>)
        .map_err(|e| OpenError::Serial {
            device: device.to_string(),
            baud,
            message: e.to_string(),
        })
}

/// Open a stream link at [`super::Link::open`]: connect (a refused connection is an error
/// now, not a silent retry), bind the listener, or open the serial port. Returns the opener for
/// later reconnections, the first stream when there is one already (not for a server), and the
/// local address (TCP).
pub(crate) async fn open_first(
    address: &Address,
) -> Result<(Opener, Option<Box<dyn ByteStream>>, Option<SocketAddr>), OpenError> {
    match address {
        Address::TcpClient(addr) => {
            let s = TcpStream::connect(addr)
                .await
                .map_err(|error| OpenError::Connect { addr: *addr, error })?;
            let _ = s.set_nodelay(true);
            let local = s.local_addr().ok();
            Ok((Opener::Client(*addr), Some(Box::new(s)), local))
        }
        Address::TcpServer(addr) => {
            let l = TcpListener::bind(addr)
                .await
                .map_err(|error| OpenError::Listen { addr: *addr, error })?;
            let local = l.local_addr().ok();
            Ok((Opener::Server(l), None, local))
        }
        Address::Serial { device, baud } => {
            let s = open_serial(device, *baud)?;
            Ok((
                Opener::Serial {
                    device: device.clone(),
                    baud: *baud,
                },
                Some(s),
                None,
            ))
        }
        Address::UdpIn(_) | Address::UdpOut(_) => Err(OpenError::NotStream(address.to_string())),
    }
}

impl Opener {
    /// The next stream after a disconnect (waits; `None` when the link is closed meanwhile).
    pub(crate) async fn reopen(
        &mut self,
        closed: &(dyn Fn() -> bool + Sync),
    ) -> Option<Box<dyn ByteStream>> {
        loop {
            if closed() {
                return None;
            }
            let next: Option<Box<dyn ByteStream>> = match self {
                Opener::Client(addr) => match TcpStream::connect(*addr).await {
                    Ok(s) => {
                        let _ = s.set_nodelay(true);
                        Some(Box::new(s))
                    }
                    Err(e) => {
                        tracing::debug!("reconnect tcp:{addr}: {e}");
                        None
                    }
                },
                Opener::Server(l) => {
                    match tokio::time::timeout(Duration::from_millis(200), l.accept()).await {
                        Ok(Ok((s, from))) => {
                            tracing::info!("tcpin: client {from} connected");
                            let _ = s.set_nodelay(true);
                            Some(Box::new(s))
                        }
                        Ok(Err(e)) => {
                            tracing::debug!("accept: {e}");
                            None
                        }
                        Err(_) => continue,
                    }
                }
                Opener::Serial { device, baud } => open_serial(device, *baud)
                    .map_err(|e| tracing::debug!("reopen: {e}"))
                    .ok(),
            };
            match next {
                Some(s) => return Some(s),
                None => tokio::time::sleep(Duration::from_secs(1)).await,
            }
        }
    }
}

/// Run one connected stream: bytes read go to `on_bytes`, frames queued on `out` are written
/// in order by a writer task. Returns when the stream ends (EOF or an error) or `closed()`.
pub(crate) async fn pump_stream(
    stream: Box<dyn ByteStream>,
    out: Arc<tokio::sync::Mutex<mpsc::UnboundedReceiver<Vec<u8>>>>,
    closed: &(dyn Fn() -> bool + Sync),
    mut on_bytes: impl FnMut(&[u8]),
) {
    let (mut reader, mut writer) = tokio::io::split(stream);
    let writer_task = tokio::spawn(async move {
        let mut rx = out.lock().await;
        while let Some(bytes) = rx.recv().await {
            if let Err(e) = writer.write_all(&bytes).await {
                tracing::warn!("stream write: {e}");
                break;
            }
        }
    });
    let mut buf = vec![0u8; 4096];
    loop {
        if closed() || writer_task.is_finished() {
            break;
        }
        match tokio::time::timeout(Duration::from_millis(200), reader.read(&mut buf)).await {
            Err(_) => continue,
            Ok(Ok(0)) => {
                tracing::warn!("the vehicle's stream closed (EOF)");
                break;
            }
            Ok(Ok(n)) => on_bytes(&buf[..n]),
            Ok(Err(e)) => {
                tracing::warn!("stream read: {e}");
                break;
            }
        }
    }
    writer_task.abort();
    let _ = writer_task.await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connection_strings_as_mavproxy_users_write_them() {
        let sa = |s: &str| s.parse::<SocketAddr>().unwrap();
        assert_eq!(
            Address::parse("udpin:0.0.0.0:14550").unwrap(),
            Address::UdpIn(sa("0.0.0.0:14550"))
        );
        assert_eq!(
            Address::parse("udp:127.0.0.1:14550").unwrap(),
            Address::UdpIn(sa("127.0.0.1:14550"))
        );
        assert_eq!(
            Address::parse("udpout:127.0.0.1:14551").unwrap(),
            Address::UdpOut(sa("127.0.0.1:14551"))
        );
        assert_eq!(
            Address::parse("tcp:127.0.0.1:5760").unwrap(),
            Address::TcpClient(sa("127.0.0.1:5760"))
        );
        assert_eq!(
            Address::parse("tcpin:0.0.0.0:5763").unwrap(),
            Address::TcpServer(sa("0.0.0.0:5763"))
        );
        let ttyusb = Address::Serial {
            device: "/dev/ttyUSB0".into(),
            baud: 57600,
        };
        for s in [
            "serial:/dev/ttyUSB0:57600",
            "/dev/ttyUSB0:57600",
            "/dev/ttyUSB0,57600",
            "serial:/dev/ttyUSB0,57600",
        ] {
            assert_eq!(Address::parse(s).unwrap(), ttyusb, "{s}");
        }
        assert_eq!(
            Address::parse("COM3:115200").unwrap(),
            Address::Serial {
                device: "COM3".into(),
                baud: 115200
            }
        );
        assert_eq!(ttyusb.to_string(), "serial:/dev/ttyUSB0:57600");
        assert_eq!(ttyusb.capacity_bytes_per_s(), Some(5760.0));
        assert!(ttyusb.is_stream() && !Address::UdpIn(sa("0.0.0.0:1")).is_stream());
    }

    #[test]
    fn bad_connection_strings_say_what_is_wrong() {
        let e = |s: &str| Address::parse(s).unwrap_err().to_string();
        assert!(
            e("/dev/ttyUSB0").contains("no baud rate"),
            "{}",
            e("/dev/ttyUSB0")
        );
        assert!(e("/dev/ttyUSB0:5760").contains("not a standard rate"));
        assert!(e("serial:/dev/ttyUSB0:fast").contains("not a number"));
        assert!(e("tcp:127.0.0.1").contains("no port"));
        assert!(e("bluetooth:aa:bb").contains("unknown kind of link \"bluetooth\""));
        assert!(e("udpin:nonsense:x").contains("udpin:HOST:PORT"));
        assert!(e("14550").contains("no kind of link"));
    }
}
