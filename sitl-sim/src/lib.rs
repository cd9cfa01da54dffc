//! Simulated autopilots.
