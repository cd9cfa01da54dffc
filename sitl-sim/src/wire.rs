//! MAVLink frames in and out of UDP datagrams: the shared implementation in `proto::wire`.

pub use proto::wire::*;
