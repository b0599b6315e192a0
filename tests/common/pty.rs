//! Pseudo-terminal pairs and byte relays for the serial-link tests, opened by the test itself
//! (no `socat`): a pty's slave end has a path (`/dev/pts/N`) that mavid opens as
//! `serial:/dev/pts/N:BAUD`, its master end is a byte stream for the peer. A relay copies two
//! streams into each other, optionally at no more than a serial link's bytes per second.
//! Included by the tests that need it with `#[path = "common/pty.rs"] mod pty;`.

#![allow(dead_code)]

use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio_serial::{SerialPort, SerialStream};

/// One pty: the master stream, the slave's path, and the slave kept open so the master does
/// not see a hang-up before the program under test opens the path.
pub struct Pty {
    /// The master end (the peer's side).
    pub master: SerialStream,
    /// The slave end's path (`/dev/pts/N`).
    pub path: String,
    /// The slave end itself: keep it open (never read) until the flight is over.
    pub slave: SerialStream,
}

/// Open a pty pair (in a tokio runtime).
pub fn open() -> std::io::Result<Pty> {
    let (master, slave) = SerialStream::pair().map_err(std::io::Error::other)?;
    let path = slave
        .name()
        .ok_or_else(|| std::io::Error::other("the pty slave has no name"))?;
    Ok(Pty {
        master,
        path,
        slave,
    })
}

/// Copy `from` into `to`, at no more than `bytes_per_s` (None: as fast as they go), until
/// either ends.
async fn copy_throttled(
    mut from: impl AsyncRead + Unpin,
    mut to: impl AsyncWrite + Unpin,
    bytes_per_s: Option<f64>,
) {
    let mut buf = [0u8; 64];
    // When the line is free again: bytes cannot be saved up while it is idle.
    let mut free_at = Instant::now();
    loop {
        let n = match from.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        if to.write_all(&buf[..n]).await.is_err() {
            return;
        }
        if let Some(rate) = bytes_per_s {
            free_at = free_at.max(Instant::now()) + Duration::from_secs_f64(n as f64 / rate);
            tokio::time::sleep_until(free_at.into()).await;
        }
    }
}

/// Relay `a` ⇄ `b` in two tasks, each direction at no more than `bytes_per_s`.
pub fn relay<A, B>(a: A, b: B, bytes_per_s: Option<f64>)
where
    A: AsyncRead + AsyncWrite + Send + 'static,
    B: AsyncRead + AsyncWrite + Send + 'static,
{
    let (ar, aw) = tokio::io::split(a);
    let (br, bw) = tokio::io::split(b);
    tokio::spawn(copy_throttled(ar, bw, bytes_per_s));
    tokio::spawn(copy_throttled(br, aw, bytes_per_s));
}
