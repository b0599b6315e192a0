//! `mavid sim`: run the bundled quadrotor as a MAVLink vehicle over UDP, TCP or a serial port
//! (see docs/sim.md).

use crate::cli::out::say;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use mavid::link::Address;
use mavid_sim::airframe::Airframe;
use mavid_sim::endpoint::{
    self, FaultSchedule, LinkFaults, Personality, SharedStream, Signing, SimConfig, SimTransport,
};

use super::Global;

/// Autopilot personality on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum AutopilotArg {
    /// ArduCopter: STABILIZE/GUIDED/GUIDED_NOGPS, thrust as climb rate, GUID_TIMEOUT 3 s.
    Ardupilot,
    /// PX4: OFFBOARD needs a > 2 Hz setpoint stream, thrust is collective thrust.
    Px4,
}

/// Flags of `mavid sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where to send telemetry (the ground station's UDP port), or `none` to only answer
    /// whoever sends to the simulator.
    #[arg(long, default_value = "127.0.0.1:14550")]
    pub out: String,
    /// Address to bind; port 0 picks a free port (printed at start).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub listen: SocketAddr,
    /// Listen for a TCP ground station here instead of UDP, one client at a time (as ArduPilot
    /// SITL's port 5760), e.g. 127.0.0.1:5760.
    #[arg(long, conflicts_with_all = ["tcp_connect", "serial"])]
    pub tcp: Option<SocketAddr>,
    /// Connect to a TCP ground station (or router) here instead of UDP, reconnecting every
    /// second until it answers (as SITL's `--serial0 tcpclient:`).
    #[arg(long, conflicts_with = "serial")]
    pub tcp_connect: Option<SocketAddr>,
    /// Talk over a serial port instead of UDP: DEVICE:BAUD (also serial:DEVICE:BAUD). At most
    /// baud/10 bytes per second are sent (the rest dropped, as an autopilot's UART does) and a
    /// simulated SiK radio reports RADIO_STATUS once a second.
    #[arg(long)]
    pub serial: Option<String>,
    /// Autopilot personality.
    #[arg(long, value_enum, default_value = "ardupilot")]
    pub autopilot: AutopilotArg,
    /// Simulated time runs this many times faster than real time (timestamps, stream rates
    /// and timeouts are in simulated time).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Seed of sensor noise, gusts and link faults.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Turn sensor noise on.
    #[arg(long)]
    pub noise: bool,
    /// Wind gust intensity (standard deviation per horizontal axis), m/s.
    #[arg(long, default_value_t = 0.0)]
    pub wind: f64,
    /// Probability 0..1 that a datagram is lost (each direction).
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Extra latency of every datagram, simulated milliseconds (each direction).
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
    /// Probability 0..1 that a datagram is duplicated (each direction).
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// MAVLink 2 signing key file: 32 raw bytes or 64 hex characters.
    #[arg(long)]
    pub signing_key: Option<PathBuf>,
    /// With --signing-key: also accept unsigned frames.
    #[arg(long)]
    pub allow_unsigned: bool,
    /// Airframe preset (`quad-450`, `quad-250`) or a TOML file.
    #[arg(long, default_value = "quad-450")]
    pub airframe: String,
    /// MAVLink system id of the vehicle.
    #[arg(long, default_value_t = 1)]
    pub sysid: u8,
    /// Cut the link (stop sending and receiving) at this simulated time, s.
    #[arg(long)]
    pub cut_link_at: Option<f64>,
    /// How long the cut lasts, simulated s (default: until the end).
    #[arg(long)]
    pub cut_link_for: Option<f64>,
    /// Simulated pilot mode change at this simulated time, s (ArduPilot → STABILIZE,
    /// PX4 → POSCTL).
    #[arg(long)]
    pub pilot_mode_change_at: Option<f64>,
    /// Stop after this much simulated time, s (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print machine-readable JSON lines (start and final statistics) instead of text.
    #[arg(long)]
    pub json: bool,
}

fn parse_key(bytes: &[u8]) -> anyhow::Result<[u8; 32]> {
    if bytes.len() == 32 {
        let mut k = [0u8; 32];
        k.copy_from_slice(bytes);
        return Ok(k);
    }
    let text = std::str::from_utf8(bytes).unwrap_or("").trim();
    if text.len() == 64 && text.chars().all(|c| c.is_ascii_hexdigit()) {
        let mut k = [0u8; 32];
        for (i, kb) in k.iter_mut().enumerate() {
            *kb = u8::from_str_radix(&text[2 * i..2 * i + 2], 16)?;
        }
        return Ok(k);
    }
    anyhow::bail!(
        "signing key file must hold 32 raw bytes or 64 hex characters (found {} bytes)",
        bytes.len()
    )
}

/// Turn the flags into a validated endpoint configuration.
pub fn config_from_args(args: &Args) -> anyhow::Result<SimConfig> {
    let out = if args.out.eq_ignore_ascii_case("none") {
        None
    } else {
        Some(args.out.parse::<SocketAddr>().with_context(|| {
            format!(
                "--out {:?} is not an address like 127.0.0.1:14550 (or `none`)",
                args.out
            )
        })?)
    };
    let airframe = if args.airframe.ends_with(".toml") {
        let text = std::fs::read_to_string(&args.airframe)
            .with_context(|| format!("cannot read airframe file {}", args.airframe))?;
        Airframe::from_toml(&text)?
    } else {
        Airframe::preset(&args.airframe)?
    };
    let signing = match &args.signing_key {
        Some(path) => {
            let bytes = std::fs::read(path)
                .with_context(|| format!("cannot read signing key file {}", path.display()))?;
            Some(Signing {
                key: parse_key(&bytes)?,
                link_id: 0,
                allow_unsigned: args.allow_unsigned,
            })
        }
        None => None,
    };
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration {d} must be a positive number of simulated seconds"
        );
    }
    let (listen, transport) = match (args.tcp, args.tcp_connect) {
        (Some(a), _) => (a, SimTransport::TcpServer),
        (None, Some(to)) => (args.listen, SimTransport::TcpClient(to)),
        (None, None) => (args.listen, SimTransport::Udp),
    };
    let cfg = SimConfig {
        out,
        listen,
        transport,
        personality: match args.autopilot {
            AutopilotArg::Ardupilot => Personality::ArduPilot,
            AutopilotArg::Px4 => Personality::Px4,
        },
        speed: args.speed,
        seed: args.seed,
        noise: args.noise,
        wind: args.wind,
        faults: LinkFaults {
            loss: args.loss,
            delay_ms: args.delay_ms,
            duplicate: args.duplicate,
        },
        schedule: FaultSchedule {
            cut_link_at: args.cut_link_at,
            cut_link_for: args.cut_link_for,
            pilot_mode_change_at: args.pilot_mode_change_at,
        },
        signing,
        airframe,
        system_id: args.sysid,
        component_id: 1,
    };
    cfg.validate()?;
    Ok(cfg)
}

/// Open `--serial DEVICE:BAUD` (in the runtime: the port registers with its reactor).
fn open_serial(spec: &str) -> anyhow::Result<SimTransport> {
    let with_kind = if spec.starts_with("serial:") {
        spec.to_string()
    } else {
        format!("serial:{spec}")
    };
    let Address::Serial { device, baud } = Address::parse(&with_kind)? else {
        anyhow::bail!("--serial {spec:?} is not DEVICE:BAUD (e.g. /dev/ttyUSB0:57600)");
    };
    let builder = tokio_serial::new(&device, baud);
    let port = tokio_serial::SerialStream::open(&builder).with_context(|| {
        format!("cannot open serial port {device} at {baud} baud (check it exists and you may open it: the dialout group)")
    })?;
    Ok(SimTransport::Stream {
        stream: SharedStream::new(port),
        baud: Some(baud),
    })
}

/// Run `mavid sim`.
pub fn run(args: Args, global: Global) -> anyhow::Result<()> {
    let mut cfg = config_from_args(&args)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let wall_limit = args
        .duration
        .map(|d| Duration::from_secs_f64(d / cfg.speed));
    let json = args.json;
    let quiet = global.quiet;
    let transport = match (&args.serial, args.tcp, args.tcp_connect) {
        (Some(s), ..) => format!("serial:{}", s.trim_start_matches("serial:")),
        (None, Some(a), _) => format!("tcpin:{a}"),
        (None, None, Some(a)) => format!("tcp:{a}"),
        (None, None, None) => "udp".to_string(),
    };
    let describe = (
        format!("{:?}", cfg.personality),
        cfg.airframe.name.clone(),
        if cfg.transport.baud().is_some()
            || args.serial.is_some()
            || args.tcp.is_some()
            || args.tcp_connect.is_some()
        {
            None
        } else {
            cfg.out
        },
        cfg.speed,
        cfg.seed,
    );
    let serial = args.serial.clone();
    let stats = rt.block_on(async move {
        if let Some(spec) = &serial {
            cfg.transport = open_serial(spec)?;
        }
        let shutdown = async move {
            match wall_limit {
                Some(d) => {
                    tokio::select! {
                        _ = tokio::time::sleep(d) => {}
                        _ = tokio::signal::ctrl_c() => {}
                    }
                }
                None => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
        };
        endpoint::run(cfg, shutdown, |addr| {
            let (pers, af, out, speed, seed) = &describe;
            let out_s = out.map(|o| o.to_string()).unwrap_or_else(|| "none".into());
            if json {
                say!(
                    "{}",
                    serde_json::json!({
                        "event": "listening",
                        "listen": addr.to_string(),
                        "transport": transport,
                        "out": out_s,
                        "autopilot": pers.to_lowercase(),
                        "airframe": af,
                        "speed": speed,
                        "seed": seed,
                    })
                );
            } else if !quiet {
                say!(
                    "mavid sim: {pers} {af} on {transport} ({addr}), sending to {out_s}, speed {speed}x, seed {seed}"
                );
            }
        })
        .await
        .map_err(anyhow::Error::from)
    })?;
    if json {
        say!(
            "{}",
            serde_json::json!({ "event": "stopped", "stats": stats })
        );
    } else if !quiet {
        say!(
            "mavid sim: stopped after {:.1} s simulated ({:.1} s wall); sent {} received {} datagrams; malformed {}, unknown {}, bad signature {}; setpoints accepted {} rejected {}",
            stats.sim_time,
            stats.wall_time,
            stats.sent,
            stats.received,
            stats.decode.malformed,
            stats.decode.unknown_message,
            stats.decode.bad_signature,
            stats.stack.setpoints_accepted,
            stats.stack.setpoints_rejected
        );
    }
    Ok(())
}
