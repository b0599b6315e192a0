//! `mavid-excitation`: excitation signals for identification flights as pure functions of
//! time, and the TOML flight plans (`plans/*.toml`) that combine them per axis.
//!
//! Nothing here does I/O beyond parsing a plan from a string; nothing reads a clock.
