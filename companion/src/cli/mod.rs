//! The subcommands' flags and their glue to the library (the binary's own modules).

pub mod flight;
pub mod monitor;
pub mod soak;
