//! The identification experiment: the explicit phase state machine, the safety envelope checked
//! on every telemetry sample, and the recorder that writes a run folder as it happens.
