//! The MAVLink edge of mavid: connection, heartbeat, commands with ack and retry, setpoint
//! stream, telemetry decoding. Conversion from the wire's f32 to f64 and to SI units happens
//! only here.
